//! `teleop`: the operator station. Today: `teleop collect --expert`, unattended demonstrations from the
//! simulator's scripted expert into a LeRobot v3 dataset (appending when the dataset exists).

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use replay::{DatasetWriter, Episode, Frame, RgbImage};
use sim::episode::{run_expert_episode, EpisodeOptions};
use sim::Task;

#[derive(Parser)]
#[command(name = "teleop", about = "Operator station: demonstration collection")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Collects demonstrations into a dataset; the last line is a JSON summary.
    Collect {
        /// Use the simulator's scripted expert (the only unattended source).
        #[arg(long, required = true)]
        expert: bool,
        #[arg(long, default_value_t = 10)]
        episodes: u64,
        #[arg(long, default_value = "cube_to_bin")]
        task: Task,
        /// First seed; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The dataset directory (created, or appended to).
        #[arg(long)]
        out: PathBuf,
    },
}

/// Recording rate: the policy's (10 Hz).
const FPS: f64 = 10.0;

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Collect {
            expert,
            episodes,
            task,
            seed,
            out,
        } => {
            if !expert {
                bail!("only --expert collection exists so far");
            }
            collect(task, episodes, seed, &out)
        }
    }
}

fn collect(task: Task, episodes: u64, seed: u64, out: &std::path::Path) -> Result<()> {
    let size = sim::world::POLICY_IMAGE;
    let mut writer = DatasetWriter::create_or_append(out, FPS, size)?;
    let bar = ProgressBar::new(episodes).with_style(ProgressStyle::with_template(
        "{prefix} {bar:30} {pos}/{len} [{elapsed}<{eta}] {msg}",
    )?);
    bar.set_prefix(format!("collect {task}"));
    let (mut kept, mut failed) = (Vec::new(), Vec::new());
    for k in 0..episodes {
        let mut episode = Episode {
            task: task.instruction().to_string(),
            frames: Vec::new(),
        };
        let outcome = run_expert_episode(task, seed + k, EpisodeOptions::default(), |record| {
            if let Some(images) = record.images {
                episode.frames.push(Frame {
                    state: record.state.to_vec(),
                    action: record.action.to_action().to_vec(),
                    images: images.clone().map(|i| RgbImage {
                        width: i.width,
                        height: i.height,
                        rgb: i.rgb,
                    }),
                });
            }
        });
        // A demonstration that failed teaches the wrong thing: it is left out (and reported).
        if outcome.metrics.success {
            kept.push(writer.append(&episode)?);
        } else {
            failed.push(seed + k);
        }
        bar.inc(1);
        bar.set_message(format!("{} kept", kept.len()));
    }
    bar.finish_and_clear();
    let info = writer.info();
    println!(
        "{}",
        serde_json::json!({"dataset": out, "task": task, "collected": kept.len(), "failed_seeds": failed,
            "total_episodes": info.total_episodes, "total_frames": info.total_frames})
    );
    Ok(())
}
