//! Handing an episode's memory back once it is written.
//!
//! An episode's frames, its camera images and the recording's encoded chunks are freed when it ends, but
//! glibc keeps freed blocks in the arena of the thread that freed them (rerun's batcher and file-sink
//! threads each have one) and gives pages back to the kernel only from the top of the main heap. The
//! recorder's resident size therefore wandered between 45 and 51 MB over an hour's soak (session 28) with
//! nothing live behind it, and a leak could not be told from that. Trimming every arena after each episode
//! keeps the resident size at what is in use, so a soak measures the recorder rather than the allocator.
//! It costs about a millisecond per episode, between episodes.

/// Returns the free pages of every malloc arena to the kernel; a no-op off glibc.
pub(super) fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks glibc's own free lists under their locks; it takes no pointers.
    unsafe {
        libc::malloc_trim(0);
    }
}
