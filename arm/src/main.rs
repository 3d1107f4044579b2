//! `arm`: the Kinova Gen3 arm daemon. So far: its kinematics commands.

use anyhow::Result;
use clap::{Parser, Subcommand};
use urdf::{ArmFrame, ArmKinematics, RobotModel};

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
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Fk { joints, frame } => {
            let q: [f64; 7] = joints
                .as_slice()
                .try_into()
                .map_err(|_| anyhow::anyhow!("expected 7 joint positions, got {}", joints.len()))?;
            if let Some(bad) = q.iter().find(|v| !v.is_finite()) {
                anyhow::bail!("joint positions must be finite, got {bad}");
            }
            let pose = ArmKinematics::new(&RobotModel::tidybot(), frame)?.fk(&q);
            println!(
                "{}",
                serde_json::json!({"position": pose.position, "quaternion": pose.quaternion})
            );
        }
    }
    Ok(())
}
