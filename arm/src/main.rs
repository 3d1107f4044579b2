//! `arm`: the Kinova Gen3 arm daemon (`arm run`) and its kinematics tools (`fk`, `ik`, `bench`).

use anyhow::Result;
use arm::{IkConfig, IkSolver};
use clap::{Parser, Subcommand};
use urdf::{ArmFrame, ArmKinematics, Pose, RobotModel};

#[derive(Parser)]
#[command(
    name = "arm",
    about = "Kinova Gen3 + Robotiq 2F-85 arm daemon and kinematics tools"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DriverKind {
    Sim,
    Ros2,
}

#[derive(clap::Args)]
struct RunArgs {
    #[command(flatten)]
    session: bus::SessionConfig,
    /// Who is in control until an episode event hands control over (`none`: nobody).
    #[arg(long, default_value = "none")]
    controller: String,
    /// Tool targets farther than this from the current tool pose are refused (m).
    #[arg(long, default_value_t = 0.5, value_parser = safety::limit_arg::positive_finite)]
    max_tool_step_m: f64,
    /// Control period (s); the loop runs once per driver report, which should come at this rate.
    #[arg(long, default_value_t = 0.01, value_parser = safety::limit_arg::positive_finite)]
    dt: f64,
    /// Lock-stepped with `sim serve --clock sim --lockstep ...`: a command takes effect at the first
    /// driver report stamped after it, so results do not depend on message timing.
    #[arg(long)]
    lockstep: bool,
    /// Keep the e-stop latch in this file too, so it outlives a restart of every process of the robot at
    /// once (read at start, written at each engage and reset; unreadable counts as engaged).
    #[arg(long, value_name = "FILE")]
    estop_file: Option<std::path::PathBuf>,
    /// What drives the joints: the simulator (`sim serve`), or ros2_control on a real Gen3
    /// (ros2_kortex in the namespace `/<robot>/hw/arm`; needs `--ros2`).
    #[arg(long, value_enum, default_value = "sim")]
    driver: DriverKind,
    /// With `--driver ros2`: the arm's joint_trajectory_controller.
    #[arg(long, default_value = "joint_trajectory_controller")]
    arm_controller: String,
    /// With `--driver ros2`: the gripper's joint_trajectory_controller (on its finger joint).
    #[arg(long, default_value = "gripper_trajectory_controller")]
    gripper_controller: String,
    /// With `--driver ros2`: the 2F-85's finger joint in the robot description.
    #[arg(long, default_value = "finger_joint")]
    gripper_joint: String,
}

#[derive(Subcommand)]
enum Command {
    /// Runs the daemon: <robot>/arm/cmd in, <robot>/arm/state out, the driver below (`--driver`).
    Run(Box<RunArgs>),
    /// Forward kinematics: prints {"position":[x,y,z],"quaternion":[x,y,z,w]} in base_link (metres, w >= 0).
    Fk {
        /// Seven joint positions in radians, joint_1 first.
        #[arg(
            num_args = 7,
            value_name = "Q",
            allow_negative_numbers = true,
            required = true
        )]
        joints: Vec<f64>,
        /// End frame: the flange (end_effector_link) or the 2F-85 TCP (tool_frame).
        #[arg(long, default_value = "tool_frame")]
        frame: ArmFrame,
    },
    /// Inverse kinematics: prints {"joints":[...],"position_error_m":..,"rotation_error_deg":..,"converged":..}.
    Ik {
        /// Target position (metres) and quaternion (x, y, z, w) in base_link.
        #[arg(
            num_args = 7,
            value_name = "X Y Z QX QY QZ QW",
            allow_negative_numbers = true,
            required = true
        )]
        target: Vec<f64>,
        /// Joints to start from (radians); default: the home posture.
        #[arg(long, num_args = 7, allow_negative_numbers = true, value_name = "Q")]
        seed: Option<Vec<f64>>,
        /// Frame the target is for.
        #[arg(long, default_value = "tool_frame")]
        frame: ArmFrame,
        /// Extra starts from spread-out postures when the first attempt does not converge.
        #[arg(long, default_value_t = 16)]
        restarts: usize,
    },
    /// IK benchmark: random reachable targets (FK of random in-limit joints) solved from home; prints the
    /// convergence rate and solve-time percentiles.
    Bench {
        #[arg(long, default_value_t = 1000)]
        targets: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
}

/// Seven finite numbers, or a clear error.
fn finite_array<const N: usize>(values: &[f64], what: &str) -> Result<[f64; N]> {
    let array: [f64; N] = values
        .try_into()
        .map_err(|_| anyhow::anyhow!("expected {N} {what}, got {}", values.len()))?;
    if let Some(bad) = array.iter().find(|v| !v.is_finite()) {
        anyhow::bail!("{what} must be finite, got {bad}");
    }
    Ok(array)
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Run(args) => {
            let RunArgs {
                session,
                controller,
                max_tool_step_m,
                dt,
                lockstep,
                estop_file,
                driver,
                arm_controller,
                gripper_controller,
                gripper_joint,
            } = *args;
            anyhow::ensure!(dt > 0.0 && dt <= 0.1, "--dt must be in (0, 0.1] s");
            anyhow::ensure!(
                driver == DriverKind::Sim || session.ros2,
                "--driver ros2 speaks to ROS 2 nodes: it needs --ros2 (on every process of the robot)"
            );
            bus::logging::init();
            let node = bus::Node::open(arm::daemon::NODE_NAME, &session)?;
            let config = arm::controller::ArmConfig {
                max_tool_step_m,
                dt,
                lockstep,
                estop_file,
                ..Default::default()
            };
            let stop = std::sync::atomic::AtomicBool::new(false);
            match driver {
                DriverKind::Sim => {
                    let driver = arm::driver::SimArmDriver::new(&node)?;
                    arm::daemon::ArmDaemon::new(node, driver, config, &controller)?.run(&stop);
                }
                DriverKind::Ros2 => {
                    let topics = arm::ros2_driver::Ros2ArmTopics {
                        arm_controller,
                        gripper_controller,
                        gripper_joint,
                        period_s: dt,
                        ..Default::default()
                    };
                    let driver = arm::ros2_driver::Ros2ArmDriver::new(&node, topics)?;
                    arm::daemon::ArmDaemon::new(node, driver, config, &controller)?.run(&stop);
                }
            }
        }
        Command::Fk { joints, frame } => {
            let q: [f64; 7] = finite_array(&joints, "joint positions")?;
            let pose = ArmKinematics::new(&RobotModel::tidybot(), frame)?.fk(&q);
            println!(
                "{}",
                serde_json::json!({"position": pose.position, "quaternion": pose.quaternion})
            );
        }
        Command::Ik {
            target,
            seed,
            frame,
            restarts,
        } => {
            let t: [f64; 7] = finite_array(&target, "target values")?;
            let norm = t[3..].iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm < 1e-6 {
                anyhow::bail!("the target quaternion has zero length");
            }
            let target = Pose {
                position: [t[0], t[1], t[2]],
                quaternion: std::array::from_fn(|i| t[3 + i] / norm),
            };
            let seed = match seed {
                Some(values) => finite_array(&values, "seed joint positions")?,
                None => arm::joints::HOME,
            };
            let solver = IkSolver::new(&RobotModel::tidybot(), frame, IkConfig::default())?;
            let solution = solver.solve_with_restarts(&target, &seed, restarts);
            println!("{}", serde_json::to_string(&solution)?);
        }
        Command::Bench {
            targets,
            seed,
            json,
        } => bench_ik(targets, seed, json)?,
    }
    Ok(())
}

/// Solves `n` random reachable targets twice: from home (first attempt only, as the daemon does from its
/// current joints) and with restarts (as `arm ik` does), timing each solve.
fn bench_ik(n: usize, seed: u64, json: bool) -> Result<()> {
    use bus::percentiles::Percentiles;
    use rand::{Rng, SeedableRng};
    let solver = IkSolver::gen3();
    let limits = solver.limits().clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let targets: Vec<Pose> = (0..n)
        .map(|_| {
            let q: [f64; 7] = std::array::from_fn(|i| {
                let (lo, hi) =
                    limits.position[i].unwrap_or((-std::f64::consts::PI, std::f64::consts::PI));
                rng.random_range(lo..hi)
            });
            solver.fk(&q)
        })
        .collect();
    let mut rows = Vec::new();
    for (name, restarts) in [
        ("single start from home", 0),
        ("with up to 16 restarts", 16),
    ] {
        let mut times_ms = Vec::with_capacity(n);
        let mut converged = 0;
        for target in &targets {
            let start = std::time::Instant::now();
            let s = solver.solve_with_restarts(target, &arm::joints::HOME, restarts);
            times_ms.push(start.elapsed().as_secs_f64() * 1e3);
            converged += usize::from(s.converged);
        }
        let p = Percentiles::of(&times_ms).ok_or_else(|| anyhow::anyhow!("no targets"))?;
        rows.push(serde_json::json!({
            "solver": name, "targets": n, "converged": converged,
            "converged_rate": converged as f64 / n as f64,
            "median_ms": p.p50, "p99_ms": p.p99, "max_ms": p.max,
        }));
    }
    if json {
        println!("{}", serde_json::Value::Array(rows));
    } else {
        println!("| solver | targets | converged | median ms | p99 ms | max ms |\n|---|---:|---:|---:|---:|---:|");
        for r in &rows {
            println!(
                "| {} | {} | {} | {:.3} | {:.3} | {:.3} |",
                r["solver"].as_str().unwrap_or(""),
                r["targets"],
                r["converged"],
                r["median_ms"].as_f64().unwrap_or(0.0),
                r["p99_ms"].as_f64().unwrap_or(0.0),
                r["max_ms"].as_f64().unwrap_or(0.0)
            );
        }
    }
    Ok(())
}
