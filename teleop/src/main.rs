//! `teleop`: the operator station. `teleop web` serves the phone page (WebXR pose streaming with a clutch, on
//! screen controls without WebXR, episode buttons); `teleop keys` drives the same station from the keyboard; `teleop collect --expert` fills a LeRobot v3 dataset
//! unattended from the simulator's scripted expert (appending when the dataset exists), with one rerun
//! recording per episode in `DIR/rrd/`; SIGINT/SIGTERM stop it after the episode in progress.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Parser, Subcommand};
use dataset::{DatasetWriter, Episode, Frame, RgbImage};
use indicatif::{ProgressBar, ProgressStyle};
use replay::rrd::EpisodeRecorder;
use sim::disturbance::Disturbance;
use sim::episode::{run_expert_episode, EpisodeOptions};
use sim::Task;
use teleop::web::PageSecurity;
use teleop::web_security::{hosts_for, PageCertificate, PairingToken};

#[derive(Parser)]
#[command(
    name = "teleop",
    about = "Operator station: phone teleop page and demonstration collection"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serves the phone page over HTTPS: open the address it prints (with its pairing token) on the phone,
    /// or on a desktop for on-screen controls.
    Web {
        #[command(flatten)]
        station: StationArgs,
        /// The page's certificate (PEM; default: one signed by the robot's CA where this machine holds its
        /// key, else a self-signed one).
        #[arg(long, value_name = "FILE", requires = "tls_key")]
        tls_cert: Option<PathBuf>,
        /// The page certificate's private key (PEM).
        #[arg(long, value_name = "FILE", requires = "tls_cert")]
        tls_key: Option<PathBuf>,
        /// A host name the phone reaches this machine by (e.g. `robot.local`), for the certificate
        /// (repeatable; the listen address is always in it).
        #[arg(long = "page-host", value_name = "NAME")]
        page_hosts: Vec<String>,
        /// Where the page's HTTP server listens (loopback by default; the phone's network interface to
        /// use a phone). Not `--listen`: that is the bus session's endpoint.
        #[arg(
            long = "http",
            value_name = "ADDRESS",
            default_value = "127.0.0.1:8080"
        )]
        http: std::net::SocketAddr,
    },
    /// Keyboard teleop in this terminal (the key map is printed; Esc quits).
    Keys {
        #[command(flatten)]
        station: StationArgs,
    },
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
        /// Seconds the expert goes on after the task succeeds, recorded: a demonstration cut at the success
        /// threshold ends mid-motion, and a policy learns to stop at the threshold (often just short of it).
        #[arg(long, default_value_t = 1.0)]
        after_success_s: f64,
        /// Control ticks (10 ms) each expert command waits before it takes effect: 2 gives the demonstrations
        /// the timing a policy meets over the lock-stepped bus (`sim::episode::BUS_COMMAND_DELAY_TICKS`);
        /// 0 (the default) applies them at once, as every dataset before this option.
        #[arg(long, default_value_t = 0)]
        command_delay_ticks: usize,
        /// Pushes per second of the executed base and hand targets (`sim::disturbance`, DART): the robot
        /// is driven off the expert's path now and then, the dataset records the expert's commands, which
        /// bring it back. 0 (the default): none.
        #[arg(long, default_value_t = 0.0)]
        disturb_rate: f64,
        /// Size of the pushes: 1 is 4 cm and 0.06 rad of the base, 2 cm of the hand (standard deviations).
        #[arg(long, default_value_t = 1.0)]
        disturb_scale: f64,
    },
}

/// What an operator station needs, whichever device drives it: the bus, the task, the first scene.
#[derive(clap::Args)]
struct StationArgs {
    #[command(flatten)]
    session: bus::SessionConfig,
    #[arg(long, default_value = "cube_to_bin")]
    task: Task,
    /// Scene seed of the first episode (a reset moves to the next).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Recording rate: the policy's (10 Hz).
const FPS: f64 = 10.0;

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Web {
            station,
            http,
            tls_cert,
            tls_key,
            page_hosts,
        } => {
            bus::logging::init();
            let node = bus::Node::open(teleop::web::CONTROLLER, &station.session)?;
            let task = station.task.to_string();
            let certificate = match (tls_cert, tls_key) {
                (Some(cert), Some(key)) => PageCertificate::from_files(&cert, &key)?,
                _ => {
                    let pki = match &station.session.pki {
                        Some(dir) => Some(dir.clone()),
                        None => bus::security::default_pki_dir().ok(),
                    };
                    PageCertificate::for_hosts(pki.as_deref(), &hosts_for(http, &page_hosts))?
                }
            };
            let origin = certificate.origin.clone();
            let security = PageSecurity {
                certificate,
                token: PairingToken::generate(),
            };
            let server = teleop::web::WebTeleop::spawn(http, security, node, &task, station.seed)?;
            // Flushed at once: a supervisor (or a test) waits for this line to know the page is up. The
            // token is the page's one secret: it is printed here for the operator, and never logged.
            eprintln!("teleop page ({origin} certificate) on {}", server.url());
            server.wait();
            Ok(())
        }
        Command::Keys { station } => {
            bus::logging::init();
            let stop = bus::shutdown::on_terminate()?;
            let node = bus::Node::open(teleop::station::CONTROLLER, &station.session)?;
            let task = station.task.to_string();
            let mut station = teleop::station::Station::new(node, &task, station.seed)?;
            teleop::terminal::run(&mut station, &stop)
        }
        Command::Collect {
            expert,
            episodes,
            task,
            seed,
            out,
            after_success_s,
            command_delay_ticks,
            disturb_rate,
            disturb_scale,
        } => {
            if !expert {
                bail!("only --expert collection exists so far");
            }
            if !(after_success_s.is_finite() && after_success_s >= 0.0) {
                bail!("--after-success-s {after_success_s}: needs a finite number of seconds >= 0");
            }
            let disturbance = Disturbance::with_scale(disturb_rate, disturb_scale);
            disturbance
                .check()
                .map_err(|e| anyhow::anyhow!("--disturb-rate/--disturb-scale: {e}"))?;
            let options = EpisodeOptions {
                after_success_s,
                command_delay_ticks,
                disturbance: (disturb_rate > 0.0).then_some(disturbance),
                ..EpisodeOptions::default()
            };
            collect(task, episodes, seed, &out, options)
        }
    }
}

fn collect(
    task: Task,
    episodes: u64,
    seed: u64,
    out: &std::path::Path,
    options: EpisodeOptions,
) -> Result<()> {
    let size = sim::world::POLICY_IMAGE;
    let mut writer = DatasetWriter::create_or_append(out, FPS, size)?;
    let bar = ProgressBar::new(episodes).with_style(ProgressStyle::with_template(
        "{prefix} {bar:30} {pos}/{len} [{elapsed}<{eta}] {msg}",
    )?);
    bar.set_prefix(format!("collect {task}"));
    let (mut kept, mut failed) = (Vec::new(), Vec::new());
    let rrd_dir = out.join("rrd");
    // SIGINT/SIGTERM let the episode in progress finish (seconds) and be kept, then stop.
    let stop = bus::shutdown::on_terminate()?;
    let mut stopped = false;
    for k in 0..episodes {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            stopped = true;
            break;
        }
        let episode_seed = seed + k;
        let mut episode = Episode {
            task: task.instruction().to_string(),
            frames: Vec::new(),
        };
        let mut recording =
            EpisodeRecorder::create(&rrd_dir, &format!("{task}-seed-{episode_seed}"))?;
        recording.event(0, 0.0, &format!("start {task} seed {episode_seed}"))?;
        recording.scene(&sim::SceneSpec::generate(task, episode_seed))?;
        let mut recorded: Result<()> = Ok(());
        let outcome = run_expert_episode(task, episode_seed, options, |record| {
            let Some(images) = record.images else { return };
            let frame = Frame {
                state: record.state.to_vec(),
                action: record.action.to_action().to_vec(),
                images: images.clone().map(|i| RgbImage {
                    width: i.width,
                    height: i.height,
                    rgb: i.rgb,
                }),
            };
            if recorded.is_ok() {
                recorded = recording
                    .step(
                        record.step as i64,
                        record.time_s,
                        [&frame.images[0], &frame.images[1]],
                        &frame.state,
                        &frame.action,
                    )
                    .and_then(|()| {
                        recording.robot(record.step as i64, record.time_s, &record.robot.into())
                    });
            }
            episode.frames.push(frame);
        });
        recorded?;
        let m = &outcome.metrics;
        let verdict = if m.success { "success" } else { "failure" };
        recording.event(
            outcome.steps as i64,
            m.elapsed_s,
            &format!("end: {verdict} after {:.1} s", m.elapsed_s),
        )?;
        // A demonstration that failed teaches the wrong thing: it stays out of the dataset (its recording is
        // kept for review under another name).
        if m.success {
            let index = writer.append(&episode)?;
            recording.finish(&rrd_dir.join(format!("episode_{index:06}.rrd")))?;
            kept.push(index);
        } else {
            recording.finish(&rrd_dir.join(format!("failed_seed_{episode_seed}.rrd")))?;
            failed.push(episode_seed);
        }
        bar.inc(1);
        bar.set_message(format!("{} kept", kept.len()));
    }
    bar.finish_and_clear();
    let info = writer.info();
    println!(
        "{}",
        serde_json::json!({"dataset": out, "recordings": rrd_dir, "task": task, "collected": kept.len(),
            "failed_seeds": failed, "stopped": stopped,
            "total_episodes": info.total_episodes, "total_frames": info.total_frames})
    );
    Ok(())
}
