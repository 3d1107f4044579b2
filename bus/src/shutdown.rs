//! A clean stop on SIGINT or SIGTERM: the flag every main loop polls (`while !stop.load(..)`), set by the
//! signal, so a process finishes what it is writing (a recorder its episode) before it exits. A second signal
//! while the first is being handled exits at once, as a user pressing Ctrl-C twice expects.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The stop flag of this process, set by SIGINT or SIGTERM. Calling it again gives another flag set by the
/// same signals.
pub fn on_terminate() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registered first, so it runs on the second signal only: the first sets `stop` below.
        signal_hook::flag::register_conditional_shutdown(signal, 130, Arc::clone(&stop))?;
        signal_hook::flag::register(signal, Arc::clone(&stop))?;
    }
    Ok(stop)
}
