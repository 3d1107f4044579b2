//! `arm`: the Kinova Gen3 arm daemon. So far: its kinematics commands.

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

#[derive(Subcommand)]
enum Command {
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
    }
    Ok(())
}
