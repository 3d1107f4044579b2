//! Log set-up shared by every binary: to stderr (stdout carries results), `RUST_LOG` to change the filter.

/// Zenoh warns on every session open that gossip is off, and on every TLS link that it skips the server's
/// name check: both our deliberate defaults (nodes are known by their certificate's common name, checked by
/// the robot's CA, not by a host name).
const DEFAULT_FILTER: &str = "warn,zenoh::net::routing::hat=error,zenoh_link_tls::utils=error";

pub fn init() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_FILTER));
    // A second init (tests, embedding) keeps the first subscriber.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
