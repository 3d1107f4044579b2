//! `stack`: the launcher of the TidyBot++-class stack. It starts and stops the processes of a session; for
//! now it carries the bus tools (soak sender/receiver, echo) and the bus latency benchmark.

mod bench;
mod bus_tools;
mod processes;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "stack",
    version,
    about = "Launcher and tools of the mobile manipulator stack"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Bus tools: a sequenced sender and receiver, and an echo node.
    #[command(subcommand)]
    Bus(bus_tools::BusCommand),
    /// Benchmarks that print tables.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() -> Result<()> {
    bus::logging::init();
    match Cli::parse().command {
        Command::Bus(cmd) => bus_tools::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
    }
}
