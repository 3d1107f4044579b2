//! Running inference on the rayon pool's own threads.
//!
//! The kernels split their products across rayon's workers (`nn::skinny`, and gemm inside candle). Called from
//! a thread outside the pool, each parallel section is handed to the workers while the caller blocks, and
//! between sections the idle workers spin (`sched_yield`) on the same cores as the caller's sequential work: on
//! two cores, three threads compete for the sequential part. Run inside the pool, the caller is one of the
//! workers, and a parallel section keeps it busy with its own share.

/// Settles how many threads the tensor work uses, once, at start, before any thread exists: where the user
/// did not say (`RAYON_NUM_THREADS`), candle's own choice (the physical cores, or the CPU mask) is written
/// there. Unset, candle works that choice out again on every matrix product, reading /proc and sysfs files:
/// 570 of the 4,289 heap allocations of a `lite` chunk (`policy bench`), and 0.8 % of a `paper` chunk's
/// time in a profile. Rayon's pool reads the same variable, so both use one count.
pub fn settle_thread_count() {
    const VARIABLE: &str = "RAYON_NUM_THREADS";
    if std::env::var_os(VARIABLE).is_none() {
        let threads = candle_core::utils::get_num_threads();
        // Before other threads exist (the caller's promise), so nothing reads the environment meanwhile.
        std::env::set_var(VARIABLE, threads.to_string());
    }
}

/// `f` run on a worker of the global pool (at once if this thread is one), its result handed back.
pub fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_closure_runs_on_a_pool_worker() {
        assert!(
            rayon::current_thread_index().is_none(),
            "tests run outside the pool"
        );
        assert!(super::on_pool(rayon::current_thread_index).is_some());
    }
}
