//! `stack`: the launcher of the TidyBot++-class stack. It starts and stops the processes of a session
//! (`stack up`, `stack eval`), and holds the operator's tools (e-stop, PKI, the comparison report).

mod compare;
mod distributed;
mod estop_cli;
mod eval;
mod horizon;
mod launch_security;
mod pki_cli;
mod realtime;
mod rollout;
mod session;
mod split_hosts;
mod up;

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
    /// Start the processes of a session (`robot`: the robot's onboard half against the simulator) and wait;
    /// Ctrl-C stops them all. `--print` shows the session as JSON.
    Up(up::UpArgs),
    /// The robot's certificate authority and node identities (mutual TLS on the bus).
    #[command(subcommand)]
    Pki(pki_cli::PkiCommand),
    /// Engage the e-stop (or --reset it: operators only); the last line is JSON: who holds it now.
    Estop(estop_cli::EStopArgs),
    /// Success rate and latency of a checkpoint over a seed sequence in the simulator, every rollout recorded;
    /// the last line is a JSON summary.
    Eval(eval::EvalArgs),
    /// The paper's comparison: DDPM-100, DDIM-15, the EDM teacher (Heun), CP-1 and CP-3 on the same scenes,
    /// as a markdown table (printed, and written with --report).
    Compare(compare::CompareArgs),
    /// The execution horizon to deploy a checkpoint with, chosen on held-out scenes (and, with --write,
    /// recorded in its config.json); the last line is a JSON summary.
    ChooseHorizon(horizon::ChooseHorizonArgs),
    /// The README demo: the committed `lite` consistency policy of a task on 3 held-out scenes, CP-1,
    /// recorded.
    Demo {
        #[arg(long, default_value_t = 3)]
        episodes: u64,
        /// cp1 (one network evaluation per chunk, the more successful with the committed model) or cp3.
        #[arg(long, value_enum, default_value = "cp1")]
        sampler: policy::sampler::SamplerKind,
        /// lift_cube (the arm alone) or cube_to_bin (drive, pick, carry, place): each has its checkpoint.
        #[arg(long, default_value = "lift_cube")]
        task: sim::Task,
        /// Rows of each chunk played before the next (the checkpoints were trained with 8).
        #[arg(long, default_value_t = eval::DEMO_N_ACTION_STEPS)]
        n_action_steps: usize,
        /// Where the recordings go.
        #[arg(long, default_value = "demo")]
        out: std::path::PathBuf,
    },
}

fn run_eval(args: &eval::EvalArgs) -> Result<()> {
    let bar = policy::train::progress_bar(&format!("eval {:?}", args.sampler));
    let summary = eval::run(args, &bar)?;
    bar.finish_and_clear();
    eprintln!("{}", summary.table());
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}

fn main() -> Result<()> {
    policy::memory::retain_freed_memory(); // in-process evaluation runs the policy here
    policy::workers::settle_thread_count();
    bus::logging::init();
    match Cli::parse().command {
        Command::Up(args) => up::run(&args),
        Command::Pki(cmd) => pki_cli::run(cmd),
        Command::Estop(args) => estop_cli::run(&args),
        Command::Eval(args) if args.hosts.outer() => {
            split_hosts::run_outer(args.clock == eval::EvalClock::Real)
        }
        Command::Compare(args) if args.hosts.outer() => {
            split_hosts::run_outer(args.clock == eval::EvalClock::Real)
        }
        Command::Eval(args) => run_eval(&args),
        Command::Compare(args) => {
            let bar = policy::train::progress_bar("compare");
            let report = compare::run(&args, &bar)?;
            bar.finish_and_clear();
            println!("{report}");
            Ok(())
        }
        Command::ChooseHorizon(args) => {
            let bar = policy::train::progress_bar("choose-horizon");
            let choice = horizon::run(&args, &bar)?;
            bar.finish_and_clear();
            for c in &choice.candidates {
                eprintln!(
                    "{:>3} rows: {}/{} succeeded, {} underruns",
                    c.n_action_steps, c.successes, c.episodes, c.underruns
                );
            }
            eprintln!("chosen: {} rows", choice.chosen);
            println!("{}", serde_json::to_string(&choice)?);
            Ok(())
        }
        Command::Demo {
            episodes,
            sampler,
            task,
            n_action_steps,
            out,
        } => {
            let demo = eval::EvalArgs::demo(task);
            anyhow::ensure!(
                demo.ckpt.join("config.json").is_file(),
                "no committed {task} checkpoint at {}",
                demo.ckpt.display()
            );
            let args = eval::EvalArgs {
                sampler,
                n_action_steps: Some(n_action_steps),
                scenes: eval::Scenes {
                    episodes,
                    ..demo.scenes
                },
                out,
                ..demo
            };
            run_eval(&args)
        }
    }
}
