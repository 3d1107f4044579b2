//! `replay`: tools for recorded datasets. `list` prints the episodes, `stats` the feature statistics, `verify`
//! checks a dataset with our reader and with pyarrow, `show` writes an episode as a rerun recording, `run`
//! plays an episode's recorded actions in the simulator.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use dataset::Dataset;

#[derive(Parser)]
#[command(
    name = "replay",
    about = "Recording and recorded datasets (LeRobot v3 layout): record, list, stats, verify, show, run"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One line per episode (index, frames, task); a JSON summary last.
    List { dataset: PathBuf },
    /// Loads every episode with our reader and checks the layout independently with pyarrow.
    Verify {
        dataset: PathBuf,
        /// Python with pyarrow (default: $TIDYBOT_PYTHON, the repository's .venv, python3).
        #[arg(long)]
        python: Option<PathBuf>,
    },
    /// Writes episode EPISODE as a rerun recording (open it with `rerun FILE`); prints its path as JSON.
    Show {
        dataset: PathBuf,
        episode: usize,
        /// Default: DATASET/rrd/show_episode_NNNNNN.rrd.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Plays episode EPISODE's recorded actions in the simulator on scene SEED (the one it was recorded on:
    /// `teleop collect --seed S0` records seed S0 + k for its k-th attempt); prints the outcome as JSON.
    ///
    /// With --bus it plays them to the robot over the bus instead (the daemons, and `sim serve` or the real
    /// hardware, already running), as controller `replay`.
    Run {
        dataset: PathBuf,
        episode: usize,
        #[arg(long)]
        seed: u64,
        /// Over the bus (with the session flags) rather than in an in-process simulator.
        #[arg(long)]
        bus: bool,
        /// With --bus: follow the simulator's ticks (`sim serve --clock sim --lockstep base,arm,replay`, the
        /// daemons with --lockstep), so the replay does not depend on the machine's load.
        #[arg(long, requires = "bus")]
        lockstep: bool,
        #[command(flatten)]
        session: bus::SessionConfig,
    },
    /// The recorder node: every episode on the bus (START to END on `<robot>/episode/event`) to one `.rrd`
    /// in --rrd-dir; with --dataset, every successful demonstration (no policy in charge) also into that
    /// dataset, with its `.rrd` in DATASET/rrd/. SIGINT/SIGTERM finish the episode in progress first.
    Record {
        #[command(flatten)]
        session: bus::SessionConfig,
        #[arg(long, default_value = "recordings")]
        rrd_dir: PathBuf,
        #[arg(long)]
        dataset: Option<PathBuf>,
        /// Follow the simulator's ticks (`sim serve --clock sim --lockstep ...,recorder`).
        #[arg(long)]
        lockstep: bool,
        /// The robot is `sim serve`: draw the scene each episode's task and seed name (cube, bin, table) into
        /// its recording. Leave it off on a real robot, whose scene no seed names.
        #[arg(long)]
        sim_scene: bool,
    },
    /// Episode EPISODE of a dataset as a ROS 2 bag in MCAP (cameras as sensor_msgs/Image, observed and
    /// commanded poses as geometry_msgs/PoseStamped, the gripper as sensor_msgs/JointState); prints per-topic
    /// counts as JSON.
    Export {
        dataset: PathBuf,
        episode: usize,
        #[arg(long)]
        mcap: PathBuf,
    },
    /// The robot's topics (cameras, states, commands, chunks, episode events, e-stops) as a ROS 2 bag in
    /// MCAP for Foxglove or `ros2 bag`, until SIGINT/SIGTERM or --seconds; prints per-topic counts as JSON.
    Bag {
        #[command(flatten)]
        session: bus::SessionConfig,
        #[arg(long)]
        mcap: PathBuf,
        #[arg(long)]
        seconds: Option<f64>,
    },
    /// meta/stats.json as a table (mean and std per component); `--json` prints it whole.
    Stats {
        dataset: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Show {
            dataset,
            episode,
            out,
        } => {
            let out = out.unwrap_or_else(|| {
                dataset
                    .join("rrd")
                    .join(format!("show_episode_{episode:06}.rrd"))
            });
            let path = replay::review::show(&dataset, episode, &out)?;
            println!("{}", serde_json::json!({ "recording": path }));
        }
        Command::Run {
            dataset,
            episode,
            seed,
            bus,
            lockstep,
            session,
        } => {
            let outcome = if bus {
                bus::logging::init();
                let node = bus::Node::open(replay::drive::CONTROLLER, &session)?;
                replay::drive::run_on_bus(&dataset, episode, seed, node, lockstep)?
            } else {
                replay::review::run(&dataset, episode, seed)?
            };
            println!("{}", serde_json::to_string(&outcome)?);
            if outcome.judged && !outcome.success {
                anyhow::bail!("the replayed episode did not succeed");
            }
        }
        Command::Record {
            session,
            rrd_dir,
            dataset,
            lockstep,
            sim_scene,
        } => {
            bus::logging::init();
            let stop = bus::shutdown::on_terminate()?;
            let node = bus::Node::open(replay::recorder::NODE_NAME, &session)?;
            let node = if lockstep {
                let clock = bus::sim_clock::SimClock::follow(&node)?;
                node.with_clock(clock)
            } else {
                node
            };
            let config = replay::recorder::RecorderConfig {
                rrd_dir,
                dataset,
                lockstep,
                sim_scene,
            };
            let mut recorder = replay::recorder::Recorder::new(node, config)?;
            let summary = recorder.run(&stop)?;
            println!(
                "{}",
                serde_json::json!({"episodes": summary.episodes,
                    "demonstrations": summary.demonstrations,
                    "frames_dropped": recorder.frames_dropped})
            );
        }
        Command::Export {
            dataset,
            episode,
            mcap,
        } => {
            let summary = replay::export::export_mcap(&dataset, episode, &mcap)?;
            println!("{}", serde_json::to_string(&summary)?);
        }
        Command::Bag {
            session,
            mcap,
            seconds,
        } => {
            bus::logging::init();
            let stop = bus::shutdown::on_terminate()?;
            let duration = match seconds {
                Some(s) if s.is_finite() && s > 0.0 => Some(std::time::Duration::from_secs_f64(s)),
                Some(s) => anyhow::bail!("--seconds {s}: a positive number of seconds"),
                None => None,
            };
            let node = bus::Node::open(replay::bag::NODE_NAME, &session)?;
            let summary = replay::bag::record(&node, &mcap, duration, &stop)?;
            println!("{}", serde_json::to_string(&summary)?);
        }
        Command::List { dataset } => {
            let d = Dataset::open(&dataset)?;
            for e in d.episodes() {
                println!(
                    "episode {:>6}  {:>5} frames  {}",
                    e.episode_index, e.length, e.task
                );
            }
            println!(
                "{}",
                serde_json::json!({"episodes": d.episodes().len(), "frames": d.num_frames(),
                    "tasks": d.tasks(), "fps": d.info().fps})
            );
        }
        Command::Verify { dataset, python } => {
            let (episodes, frames) = replay::verify::with_our_reader(&dataset)?;
            let python = python.unwrap_or_else(replay::verify::default_python);
            let report = replay::verify::with_pyarrow(&dataset, &python)?;
            println!(
                "{}",
                serde_json::json!({"episodes": episodes, "frames": frames, "pyarrow": report})
            );
        }
        Command::Stats { dataset, json } => {
            let d = Dataset::open(&dataset)?;
            let text = std::fs::read_to_string(dataset::layout::stats_path(d.root()))?;
            let stats: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&text)?;
            if json {
                println!("{}", serde_json::Value::Object(stats));
            } else {
                println!("| feature | count | mean | std |\n|---|---:|---|---|");
                for (name, s) in &stats {
                    let fmt = |v: &serde_json::Value| {
                        let mut out = Vec::new();
                        flatten(v, &mut out);
                        out.iter()
                            .map(|x| format!("{x:.3}"))
                            .collect::<Vec<_>>()
                            .join(" ")
                    };
                    println!(
                        "| {name} | {} | {} | {} |",
                        s["count"][0],
                        fmt(&s["mean"]),
                        fmt(&s["std"])
                    );
                }
            }
        }
    }
    Ok(())
}

fn flatten(v: &serde_json::Value, out: &mut Vec<f64>) {
    match v {
        serde_json::Value::Array(a) => a.iter().for_each(|x| flatten(x, out)),
        other => out.extend(other.as_f64()),
    }
}
