//! The allocator setting that tensor work needs on Linux.
//!
//! Every candle operation allocates its output. glibc serves blocks over its mmap threshold (128 KiB at
//! first; one `lite` activation at batch 16 is several MB) with a fresh mapping, and hands the free top of
//! the heap back to the kernel once it passes the trim threshold. A training step therefore faulted its
//! whole working set in again, page by page: a third of a `lite` teacher step was page faults. Keeping freed
//! memory for reuse made that step about 1.6x faster on the 2-core machine (1.2 -> 2.0 steps/s, measured
//! with the same settings as environment variables). Results do not change: the allocator does no
//! arithmetic. The cost is that the resident size stays at its peak.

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

/// Heap allocations made while `f` ran, by every thread, as counted by `stats_alloc::INSTRUMENTED_SYSTEM`
/// (the `policy` binary's global allocator): `None` where that allocator is not the process's (nothing counted).
pub fn allocations<R>(f: impl FnOnce() -> R) -> (R, Option<Allocations>) {
    let counter = &stats_alloc::INSTRUMENTED_SYSTEM;
    let installed = counter.stats().allocations > 0;
    let region = stats_alloc::Region::new(counter);
    let result = f();
    let change = region.change();
    let counted = installed.then_some(Allocations {
        count: change.allocations + change.reallocations,
        bytes: change.bytes_allocated as u64,
    });
    (result, counted)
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
