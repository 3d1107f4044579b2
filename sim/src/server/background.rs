//! The simulator's server on a thread of its own, for tests and tools that want it in-process.

use super::*;

/// A server on its own thread (tests, and tools that want the simulator in-process): it stops when this is
/// dropped.
pub struct BackgroundServer {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<Result<()>>>,
}

impl BackgroundServer {
    /// Starts a server with `session` and `config`; returns once it serves (its liveliness token is declared).
    pub fn spawn(session: SessionConfig, config: ServerConfig) -> Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let mut server = match SimServer::new(&session, config) {
                Ok(server) => {
                    ready_tx.send(Ok(())).ok();
                    server
                }
                Err(err) => {
                    ready_tx.send(Err(err.to_string())).ok();
                    return Err(err);
                }
            };
            server.run(&flag)
        });
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self {
                stop,
                handle: Some(handle),
            }),
            Ok(Err(reason)) => anyhow::bail!("the simulator did not start: {reason}"),
            Err(_) => anyhow::bail!("the simulator thread ended before starting"),
        }
    }
}

impl Drop for BackgroundServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(handle) = self.handle.take() {
            if let Ok(Err(err)) = handle.join() {
                tracing::warn!("simulator stopped with: {err}");
            }
        }
    }
}
