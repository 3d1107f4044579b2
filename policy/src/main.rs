//! `policy`: Consistency Policy tools. So far: `policy bench`.

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "policy",
    about = "Consistency Policy training, sampling and benchmarks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Batch-1 latency of each sampler's network work, parameter counts, bf16, training throughput.
    Bench {
        /// Presets to measure.
        #[arg(long, value_delimiter = ',', default_value = "lite,paper")]
        presets: Vec<String>,
        /// Timed runs per fast sampler (a quarter of that for DDPM-100 and Heun).
        #[arg(long, default_value_t = 20)]
        runs: usize,
        /// Also print one JSON object with the same figures on the last line.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Bench {
            presets,
            runs,
            json,
        } => policy::bench::run(&presets, runs, json),
    }
}
