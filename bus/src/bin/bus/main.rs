//! `bus`: tools for the bus itself, as separate processes: a sequenced sender and receiver (the
//! cross-process soak test), an echo node and the round-trip latency benchmark it serves, and a delay proxy
//! that makes a slow link where the kernel has no netem; and the robot's router on hardware.

mod bench;
mod echo;
mod router;
mod soak;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "bus",
    version,
    about = "Tools for the stack's bus (Zenoh, CDR)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Publish COUNT sequenced JointState messages on <robot>/bench/<topic>, once the receiver is alive.
    Send(soak::SendArgs),
    /// Receive until COUNT messages arrived (or TIMEOUT seconds pass without one); print one JSON line of counts.
    Recv(soak::RecvArgs),
    /// Echo <robot>/bench/{image,command}/ping back on .../pong until the benchmark node leaves.
    Echo(echo::EchoArgs),
    /// Round-trip latency over Zenoh on loopback between two processes (this one and `bus echo`): an 84x84
    /// image and a small command, back to back and paced like a control loop, as a table.
    Bench(bench::BenchArgs),
    /// Relay TCP with a one-way delay and jitter each way (a slow link where the kernel has no netem).
    DelayProxy(bus::delay_proxy::DelayProxyArgs),
    /// The robot's router on hardware (where no simulator is the hub): mutual TLS and the access control of
    /// the robot's PKI; reports the connected identities on <robot>/status/router.
    Router(router::RouterArgs),
}

fn main() -> Result<()> {
    bus::logging::init();
    match Cli::parse().command {
        Command::Send(a) => soak::send(a),
        Command::Recv(a) => soak::recv(a),
        Command::Echo(a) => echo::echo(a),
        Command::Bench(a) => bench::run(a),
        Command::DelayProxy(a) => bus::delay_proxy::serve(&a),
        Command::Router(a) => router::serve(a),
    }
}

#[cfg(test)]
mod tests {
    use bus::pki::{Role, LOCAL_IDENTITIES};

    #[test]
    fn every_tool_has_a_viewer_identity_in_the_local_pki() {
        for name in [
            crate::soak::SEND_NODE,
            crate::soak::RECV_NODE,
            crate::echo::ECHO_NODE,
            crate::echo::BENCH_NODE,
        ] {
            let role = LOCAL_IDENTITIES
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, r)| *r);
            assert_eq!(role, Some(Role::Viewer), "{name}");
        }
    }

    #[test]
    fn the_router_has_an_identity_that_may_drive_nothing() {
        let role = LOCAL_IDENTITIES
            .iter()
            .find(|(n, _)| *n == crate::router::ROUTER_NODE)
            .map(|(_, r)| *r);
        assert_eq!(role, Some(Role::Viewer));
    }
}
