//! The operator station's bus side, shared by every human command source (the phone page, the keyboard):
//! the episode buttons through the episode state machine, and phone-like samples through the clutch into
//! base and arm targets, published as the `teleop` controller while a teleop episode runs.

use std::time::Duration;

use anyhow::Result;
use bus::lockstep::Newest;
use bus::msg::geometry_msgs::Pose as PoseMsg;
use bus::msg::tidybot_msgs::{ArmCommand, ArmState, BaseCommand, BaseState};
use bus::{Delivery, Node, Publisher, Qos};
use serde::{Deserialize, Serialize};

use crate::clutch::{Clutch, DevicePose, Mode, Targets};
use crate::episode::{EpisodeOperator, EpisodeState};

/// The `source` and controller name of a human operator.
pub const CONTROLLER: &str = "teleop";

#[derive(Debug, Clone, Copy, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeAction {
    Start,
    End,
    Reset,
}

/// Counters and state, for people (`/status`, the page, the terminal).
#[derive(Debug, Clone, Default, Serialize)]
pub struct StationStatus {
    pub received: u64,
    pub stale: u64,
    pub malformed: u64,
    /// WebSocket upgrades refused: no pairing token, or another Origin (the page and `/status` without
    /// the token are refused too, uncounted: they cannot drive anything).
    pub refused: u64,
    pub commands_sent: u64,
    pub episode: String,
    pub episode_index: u32,
    pub clutch: bool,
    /// Whether the e-stop is engaged, and by whom (`source: reason`).
    pub estop: Option<String>,
    pub last_error: Option<String>,
}

/// One phone-like sample: which target, whether the clutch is held, the device pose, the gripper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub mode: Mode,
    pub clutch: bool,
    pub device: DevicePose,
    pub gripper: f64,
}

pub struct Station {
    episodes: EpisodeOperator,
    base_cmd: Publisher<BaseCommand>,
    arm_cmd: Publisher<ArmCommand>,
    base_state: Newest<BaseState>,
    arm_state: Newest<ArmState>,
    clutch: Clutch,
    targets: Option<Targets>,
    first_seed: u64,
    /// The station holds the e-stop's latch too, so it survives a restart of both daemons.
    estop: safety::EStopLatch,
    estop_switch: safety::EStopSwitch,
    pub status: StationStatus,
    /// The daemons obey the controller only while it is alive.
    _alive: bus::liveliness::AliveToken,
}

impl Station {
    /// The station as node `node` (its name is the controller the daemons obey: `teleop`), episodes of
    /// `task` from scene `first_seed`.
    pub fn new(node: Node, task: &str, first_seed: u64) -> Result<Self> {
        let keys = node.keys().clone();
        Ok(Self {
            base_cmd: node.publisher(&keys.base_cmd_from(CONTROLLER)?, Qos::COMMAND)?,
            arm_cmd: node.publisher(&keys.arm_cmd_from(CONTROLLER)?, Qos::COMMAND)?,
            _alive: node.declare_alive()?,
            base_state: Newest::new(node.subscriber(&keys.base_state(), Delivery::Latest(1))?),
            estop: safety::EStopLatch::new(&node, None)?,
            estop_switch: safety::EStopSwitch::new(&node)?,
            arm_state: Newest::new(node.subscriber(&keys.arm_state(), Delivery::Latest(1))?),
            episodes: EpisodeOperator::new(node, task, first_seed)?,
            clutch: Clutch::default(),
            targets: None,
            first_seed,
            status: StationStatus::default(),
        })
    }

    /// Takes in the e-stop's messages and answers who asks about it; whether it is engaged. Called
    /// steadily (the terminal's loop, the page server's ticker) so the latch is held while nobody looks.
    pub fn poll_estop(&mut self) -> bool {
        self.estop.poll()
    }

    pub fn status(&mut self) -> StationStatus {
        let engaged = self.poll_estop();
        let mut s = self.status.clone();
        s.estop = engaged.then(|| {
            let by = self.estop.engaged_by().cloned().unwrap_or_default();
            format!("{}: {}", by.source, by.reason)
        });
        s.episode = match self.episodes.control().state() {
            EpisodeState::Idle => "idle".into(),
            EpisodeState::Running { controller } => format!("running ({controller})"),
            EpisodeState::Ended { success } => format!("ended (success: {success})"),
        };
        s.episode_index = self.episodes.control().index();
        s.clutch = self.clutch.engaged();
        s
    }

    /// Start hands control to the operator, End takes it back, Reset resets the scene to the next seed.
    pub fn episode(&mut self, action: EpisodeAction) -> Result<(), String> {
        let result = match action {
            EpisodeAction::Start => self.episodes.start(CONTROLLER).map(|_| ()),
            // On the simulator its judgement decides; on a real robot the operator's End means the task
            // was done (a failed attempt is abandoned with Reset), so the recorder keeps it as a
            // demonstration.
            EpisodeAction::End => match self.episodes.judge(Duration::from_secs(2)) {
                Ok(Some(judged)) => {
                    let verdict = if judged.success { "success" } else { "failure" };
                    let detail =
                        format!("ended by the operator; the simulator judged it a {verdict}");
                    self.episodes.end(judged.success, &detail).map(|_| ())
                }
                Ok(None) => self.episodes.end(true, "ended by the operator").map(|_| ()),
                Err(e) => Err(e),
            },
            EpisodeAction::Reset => {
                let seed = self.first_seed + u64::from(self.episodes.control().index()) + 1;
                self.episodes
                    .reset(seed, Duration::from_secs(5))
                    .map(|_| ())
            }
        };
        // Every grip starts again from where the robot is.
        self.targets = None;
        self.clutch = Clutch::default();
        if let Err(e) = &result {
            self.status.last_error = Some(e.clone());
        }
        result
    }

    /// Engages the e-stop (anyone may), or with `engage` false resets it (this station is an operator):
    /// after a reset nothing moves until the next Start. Every grip starts again from where the robot is.
    pub fn estop(&mut self, engage: bool, reason: &str) -> Result<()> {
        self.estop_switch.press(engage, CONTROLLER, reason)?;
        self.targets = None;
        self.clutch = Clutch::default();
        Ok(())
    }

    /// The robot's targets as it holds them now (where a new grip starts from).
    fn measured(&mut self) -> Option<Targets> {
        let base = self.base_state.get()?.pose;
        let arm = self.arm_state.get()?.clone();
        let p = arm.tool_pose.position;
        let q = arm.tool_pose.orientation;
        Some(Targets {
            base,
            tool: urdf::Pose {
                position: [p.x, p.y, p.z],
                quaternion: [q.x, q.y, q.z, q.w],
            },
            gripper: arm.gripper,
        })
    }

    /// One sample: new targets through the clutch, published while a teleop episode runs.
    pub fn sample(&mut self, sample: Sample) -> Result<()> {
        let running = matches!(
            self.episodes.control().state(),
            EpisodeState::Running { controller } if controller == CONTROLLER
        );
        if !running {
            return Ok(());
        }
        let Some(measured) = self.measured() else {
            anyhow::bail!("no base/arm state yet: is the robot up?");
        };
        let current = *self.targets.get_or_insert(measured);
        let mut targets = self.clutch.update(
            sample.mode,
            sample.clutch,
            sample.device,
            current,
            measured.base,
        );
        if sample.gripper.is_finite() {
            targets.gripper = sample.gripper.clamp(0.0, 1.0);
        }
        self.targets = Some(targets);
        let mut base = BaseCommand {
            mode: BaseCommand::MODE_POSE,
            source: CONTROLLER.into(),
            target: targets.base,
            ..Default::default()
        };
        let mut arm = ArmCommand {
            mode: ArmCommand::MODE_TOOL_POSE,
            source: CONTROLLER.into(),
            tool_pose: PoseMsg::new(targets.tool.position, targets.tool.quaternion),
            gripper: targets.gripper,
            ..Default::default()
        };
        self.base_cmd.publish(&mut base)?;
        self.arm_cmd.publish(&mut arm)?;
        self.status.commands_sent += 1;
        Ok(())
    }
}
