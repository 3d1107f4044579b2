//! `sim`: the simulator's command line. `expert` scores the scripted expert, `scene` prints what a seed puts
//! where, `sheet` writes a contact sheet of an expert episode, `bench` measures physics and rendering speed,
//! `serve` runs it on the bus.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use sim::digest::EpisodeDigest;
use sim::episode::{run_expert_episode, EpisodeOptions};
use sim::render::Image;
use sim::robot::LowLevelCommand;
use sim::server::{ServerConfig, SimServer, Timing};
use sim::world::{Camera, World};
use sim::Task;

#[derive(Parser)]
#[command(
    name = "sim",
    about = "Simulator of the TidyBot++-class mobile manipulator"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once at start-up: the size of the largest variant (the bus flags) costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Runs the scripted expert over N seeds; the last line is a JSON summary with a digest of every state
    /// and image.
    Expert {
        #[arg(long, default_value = "cube_to_bin")]
        task: Task,
        #[arg(long, default_value_t = 100)]
        episodes: u64,
        /// First seed; episode k uses seed + k.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Skip rendering (faster; the digest then covers states only).
        #[arg(long)]
        no_images: bool,
    },
    /// Prints the scene each seed names (cube, bin and table placements in the odometry frame the robot starts
    /// at), one JSON object per line: where the objects of an evaluation's rollouts were.
    Scene {
        #[arg(long, default_value = "cube_to_bin")]
        task: Task,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Seeds seed..seed+episodes.
        #[arg(long, default_value_t = 1)]
        episodes: u64,
    },
    /// Writes a PNG contact sheet of both cameras over one expert episode.
    Sheet {
        #[arg(long, default_value = "cube_to_bin")]
        task: Task,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = "sim_sheet.png")]
        out: PathBuf,
        /// Image size of each tile.
        #[arg(long, default_value_t = 168)]
        size: u32,
        /// One row every this many policy steps (0.1 s each).
        #[arg(long, default_value_t = 15)]
        every: usize,
    },
    /// Runs the simulator on the bus, standing in for the hardware (see `sim::server`).
    Serve {
        #[command(flatten)]
        session: bus::SessionConfig,
        #[arg(long, default_value = "cube_to_bin")]
        task: Task,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// `real`: one tick per 10 ms of wall time. `sim`: simulated time on <robot>/sim/clock, as fast as possible.
        #[arg(long, default_value = "real", value_parser = ["real", "sim"])]
        clock: String,
        /// With `--clock sim`: wait each tick for a command from these nodes (by their `source`), while alive.
        #[arg(long, value_delimiter = ',')]
        lockstep: Vec<String>,
        /// Longest wait for a lock-stepped client per tick (ms) before going on without it.
        #[arg(long, default_value_t = 1000)]
        lockstep_timeout_ms: u64,
        /// Camera frames a second (0: none, where `camera run` gives the images).
        #[arg(long, default_value_t = 10.0)]
        camera_hz: f64,
        /// Camera image size, WIDTHxHEIGHT.
        #[arg(long, default_value = "84x84", value_parser = parse_size)]
        image_size: (u32, u32),
        /// Control rate of the simulated hardware (Hz): 100 by default, 250 for a base loop like TidyBot++'s.
        #[arg(long, default_value_t = 1.0 / bus::layout::CONTROL_DT)]
        control_hz: f64,
        /// Stop after this many seconds of wall time (0: run until killed).
        #[arg(long, default_value_t = 0.0)]
        max_wall_s: f64,
    },
    /// Prints physics steps per second and frames per second per camera (one core).
    Bench {
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Expert {
            task,
            episodes,
            seed,
            no_images,
        } => expert(task, episodes, seed, no_images),
        Command::Scene {
            task,
            seed,
            episodes,
        } => {
            for k in 0..episodes {
                let scene = sim::scene::SceneSpec::generate(task, seed + k);
                println!("{}", serde_json::to_string(&scene)?);
            }
            Ok(())
        }
        Command::Sheet {
            task,
            seed,
            out,
            size,
            every,
        } => sheet(task, seed, &out, size, every.max(1)),
        Command::Bench { seconds, json } => bench(seconds, json),
        Command::Serve {
            session,
            task,
            seed,
            clock,
            lockstep,
            lockstep_timeout_ms,
            camera_hz,
            image_size,
            control_hz,
            max_wall_s,
        } => {
            anyhow::ensure!(
                (10.0..=1000.0).contains(&control_hz),
                "--control-hz must be in 10..1000"
            );
            bus::logging::init();
            let timing = if clock == "sim" {
                Timing::Simulated {
                    lockstep,
                    lockstep_timeout: Duration::from_millis(lockstep_timeout_ms),
                }
            } else {
                Timing::RealTime
            };
            let config = ServerConfig {
                task,
                seed,
                timing,
                camera_hz,
                image_size,
                control_dt: 1.0 / control_hz,
                ..ServerConfig::default()
            };
            let mut server = SimServer::new(&session, config)?;
            let stop = Arc::new(AtomicBool::new(false));
            if max_wall_s > 0.0 {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    std::thread::sleep(Duration::from_secs_f64(max_wall_s));
                    stop.store(true, Ordering::Relaxed);
                });
            }
            server.run(&stop)
        }
    }
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, got `{s}`"))?;
    let parse = |v: &str| {
        v.parse::<u32>()
            .ok()
            .filter(|n| (8..=4096).contains(n))
            .ok_or_else(|| format!("image sides are 8..4096 pixels, got `{v}`"))
    };
    Ok((parse(w)?, parse(h)?))
}

fn expert(task: Task, episodes: u64, seed: u64, no_images: bool) -> Result<()> {
    let bar = ProgressBar::new(episodes).with_style(ProgressStyle::with_template(
        "{prefix} {bar:30} {pos}/{len} {msg} [{elapsed}]",
    )?);
    bar.set_prefix(format!("expert {task}"));
    let options = EpisodeOptions {
        image_size: (!no_images).then_some(sim::world::POLICY_IMAGE),
        ..EpisodeOptions::default()
    };
    let mut digest = EpisodeDigest::new();
    let (mut successes, mut total_time) = (0u64, 0.0);
    let mut failed = Vec::new();
    for k in 0..episodes {
        let outcome = run_expert_episode(task, seed + k, options, |_| {});
        digest.add_digest(&outcome.digest);
        if outcome.metrics.success {
            successes += 1;
            total_time += outcome.metrics.success_time_s.unwrap_or(0.0);
        } else {
            failed.push(seed + k);
        }
        bar.inc(1);
        bar.set_message(format!("{successes} ok"));
        eprintln!("{}", serde_json::to_string(&outcome.metrics)?);
    }
    bar.finish_and_clear();
    let summary = serde_json::json!({
        "task": task,
        "episodes": episodes,
        "first_seed": seed,
        "successes": successes,
        "success_rate": if episodes > 0 { successes as f64 / episodes as f64 } else { 0.0 },
        "mean_success_time_s": if successes > 0 { total_time / successes as f64 } else { 0.0 },
        "failed_seeds": failed,
        "images": !no_images,
        "digest": digest.hex(),
    });
    println!("{summary}");
    Ok(())
}

fn sheet(task: Task, seed: u64, out: &std::path::Path, size: u32, every: usize) -> Result<()> {
    let mut tiles: Vec<Image> = Vec::new();
    let outcome = run_expert_episode(
        task,
        seed,
        EpisodeOptions {
            image_size: Some((size, size)),
            ..EpisodeOptions::default()
        },
        |record| {
            if let Some(images) = record.images {
                if record.step % every == 0 {
                    tiles.extend(images.iter().cloned());
                }
            }
        },
    );
    sim::sheet::write_png(&sim::sheet::tile(&tiles, 2, 4), out)?;
    println!(
        "{}",
        serde_json::json!({"sheet": out, "rows": tiles.len() / 2, "columns": ["base", "wrist"],
            "success": outcome.metrics.success, "steps": outcome.steps})
    );
    Ok(())
}

fn bench(seconds: f64, json: bool) -> Result<()> {
    // Physics: the world stepped under a hold command (robot still, cube resting, judge running).
    let mut world = World::new(Task::CubeToBin, 0);
    let hold = LowLevelCommand::hold(world.robot());
    let start = Instant::now();
    let mut ticks = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        world.step(&hold);
        ticks += 1;
    }
    let control_hz = ticks as f64 / start.elapsed().as_secs_f64();
    let physics_hz = control_hz * (sim::world::CONTROL_DT / sim::physics::PHYSICS_DT);
    let mut rows = vec![
        (
            "robot at rest: control ticks / s (10 ms each)".to_string(),
            control_hz,
        ),
        ("robot at rest: physics steps / s".to_string(), physics_hz),
    ];
    // Busy worlds: expert episodes without rendering (robot moving, IK, cube carried, falling, settling).
    let start = Instant::now();
    let (mut ticks, mut seed) = (0.0, 0);
    while start.elapsed().as_secs_f64() < seconds {
        let outcome =
            run_expert_episode(Task::CubeToBin, seed, EpisodeOptions::states_only(), |_| {});
        ticks += outcome.metrics.elapsed_s / sim::world::CONTROL_DT;
        seed += 1;
    }
    let busy_hz = ticks / start.elapsed().as_secs_f64();
    rows.push((
        "expert episodes (with IK): control ticks / s".to_string(),
        busy_hz,
    ));
    rows.push((
        "expert episodes: physics steps / s".to_string(),
        busy_hz * (sim::world::CONTROL_DT / sim::physics::PHYSICS_DT),
    ));
    for camera in Camera::ALL {
        for (w, h) in [(84, 84), (320, 240)] {
            let start = Instant::now();
            let mut frames = 0u64;
            while start.elapsed().as_secs_f64() < seconds / 2.0 {
                std::hint::black_box(world.render(camera, w, h));
                frames += 1;
            }
            rows.push((
                format!("{} camera {w}x{h} frames / s", camera.name()),
                frames as f64 / start.elapsed().as_secs_f64(),
            ));
        }
    }
    if json {
        let map: serde_json::Map<String, serde_json::Value> = rows
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::json!(v)))
            .collect();
        println!("{}", serde_json::Value::Object(map));
    } else {
        println!("| measurement | rate |\n|---|---|");
        for (name, value) in rows {
            println!("| {name} | {value:.0} |");
        }
    }
    Ok(())
}
