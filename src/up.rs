//! `stack up SESSION`: starts the processes of a session and waits, until Ctrl-C or SIGTERM (then it stops
//! them all and exits 0) or until one of them exits (then it stops the others and says which). `robot` is
//! the robot's onboard half against the simulator, on the wall clock, which a laptop's `policy serve` and an
//! operator join as clients. `--print` shows the plan as JSON instead; `--plan FILE` runs one from a file.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use bus::SessionConfig;
use clap::{Args, ValueEnum};
use policy::checkpoint::Checkpoint;
use policy::config::PolicyConfig;
use sim::Task;

use crate::launch_security::LaunchSecurity;
use crate::session::nodes::Bus;
use crate::session::{RobotOptions, Running, SessionPlan, START_LIMIT};

/// The sessions `stack up` knows by name.
#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SessionName {
    /// sim serve (the router, standing in for the hardware), base run, arm run, executor run.
    Robot,
}

#[derive(Args, Debug)]
pub struct UpArgs {
    /// The session to start.
    #[arg(value_enum, required_unless_present = "plan")]
    pub session: Option<SessionName>,
    /// Run the plan in this JSON file (as `--print` writes it) instead of a named session.
    #[arg(long, conflicts_with = "session")]
    pub plan: Option<PathBuf>,
    /// Print the plan as JSON and exit, starting nothing.
    #[arg(long)]
    pub print: bool,
    /// The router's loopback port, which every process of the session connects to.
    #[arg(long, default_value_t = 7447)]
    pub port: u16,
    /// More endpoints the router listens on (e.g. the robot's address on the laptop's network).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub also_listen: Vec<String>,
    #[arg(long, default_value = "lift_cube")]
    pub task: Task,
    /// The checkpoint the robot side is to serve: the cameras render the size its encoder takes and the
    /// executor plays the execution horizon it deploys (else 84x84 and 8 rows).
    #[arg(long)]
    pub ckpt: Option<PathBuf>,
    /// Rows of each chunk the executor plays (overrides the checkpoint's).
    #[arg(long)]
    pub n_action_steps: Option<usize>,
    /// Rows of each new chunk the executor blends with the one it replaces.
    #[arg(long, default_value_t = 0)]
    pub blend_rows: usize,
    /// Whom the daemons obey until an episode event names someone (`none`, `teleop`, ...).
    #[arg(long, default_value = "none")]
    pub controller: String,
    /// Stop after this many seconds of wall time (0: until stopped).
    #[arg(long, default_value_t = 0)]
    pub max_wall_s: u32,
    /// Lock-step the session on simulated time with these nodes (e.g. `base,arm,replay` for a replay that
    /// must not drift); by default it runs on the wall clock, as on a robot.
    #[arg(long, value_delimiter = ',')]
    pub lockstep: Vec<String>,
    /// Where each process logs (`<name>.log`) and the plan is kept (`session.json`).
    #[arg(long, default_value = "logs")]
    pub logs: PathBuf,
    /// The PKI every process authenticates with (default: each process's own default, as when started
    /// by hand).
    #[arg(long, value_name = "DIR")]
    pub pki: Option<PathBuf>,
    /// Plain TCP on loopback, no authentication (never on a robot).
    #[arg(long)]
    pub insecure: bool,
}

/// The plan `args` ask for.
/// The security every process is given: the PKI or `--insecure` asked for, else each process's default.
fn security(args: &UpArgs) -> LaunchSecurity {
    LaunchSecurity::as_named(args.pki.as_deref(), args.insecure)
}

pub fn plan(args: &UpArgs) -> Result<SessionPlan> {
    if let Some(file) = &args.plan {
        let text = std::fs::read_to_string(file)
            .with_context(|| format!("reading the plan {}", file.display()))?;
        let plan: SessionPlan = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a session plan", file.display()))?;
        plan.validate()?;
        return Ok(plan);
    }
    // Without a checkpoint: the policy's image size and the presets' execution horizon.
    let mut image_size = sim::world::POLICY_IMAGE.0 as usize;
    let mut n_action_steps = PolicyConfig::preset("lite")?.n_action_steps;
    if let Some(ckpt) = &args.ckpt {
        let mut config = Checkpoint::read_meta(ckpt)
            .with_context(|| format!("reading {}", ckpt.display()))?
            .config;
        config.deploy(args.n_action_steps)?;
        (image_size, n_action_steps) = (config.observation.image_size, config.n_action_steps);
    }
    let bus = Bus {
        port: args.port,
        security: security(args).child_args(),
        lockstep: false,
    };
    let options = RobotOptions {
        task: args.task,
        image_size,
        n_action_steps: args.n_action_steps.unwrap_or(n_action_steps),
        blend_rows: args.blend_rows,
        controller: args.controller.clone(),
        also_listen: args.also_listen.clone(),
        max_wall_s: (args.max_wall_s > 0).then_some(args.max_wall_s),
        lockstep: args.lockstep.clone(),
    };
    Ok(match args.session {
        Some(SessionName::Robot) | None => crate::session::robot(&bus, &options),
    })
}

pub fn run(args: &UpArgs) -> Result<()> {
    let plan = plan(args)?;
    if args.print {
        println!("{}", serde_json::to_string_pretty(&plan)?);
        return Ok(());
    }
    let stop = bus::shutdown::on_terminate().context("installing the signal handler")?;
    let port = plan.port;
    let mut running = Running::launch(plan, &args.logs)?;
    let watcher_config = security(args).apply(SessionConfig::client_of(port));
    let watcher = running
        .join_when_up("viewer", &watcher_config, START_LIMIT)
        .context("joining the session's router")?;
    let alive = watcher.watch_alive()?;
    running.wait_until_up(&alive, START_LIMIT)?;
    eprintln!(
        "up on {} (logs in {}); Ctrl-C stops every process",
        running.hub(),
        args.logs.display()
    );
    println!(
        "{}",
        serde_json::json!({"up": true, "hub": running.hub(), "logs": running.logs()})
    );
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        if let Some((name, status)) = running.exited() {
            if status.success() {
                eprintln!("{name} ended; stopping the others");
                return Ok(());
            }
            bail!(
                "{name} exited ({status}); its log is in {}",
                args.logs.display()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    eprintln!("stopping");
    Ok(())
}
