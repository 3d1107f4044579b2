//! Running inference on the rayon pool's own threads.
//!
//! The kernels split their products across rayon's workers (`nn::skinny`, and gemm inside candle). Called from
//! a thread outside the pool, each parallel section is handed to the workers while the caller blocks, and
//! between sections the idle workers spin (`sched_yield`) on the same cores as the caller's sequential work: on
//! two cores, three threads compete for the sequential part. Run inside the pool, the caller is one of the
//! workers, and a parallel section keeps it busy with its own share.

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
