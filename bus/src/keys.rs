//! Key expressions: `<robot>/<part>/<topic>`, with the robot name from configuration (default `tidybot`).

use std::fmt;

pub const DEFAULT_ROBOT: &str = "tidybot";

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid key element `{element}`: {reason}")]
pub struct KeyError {
    pub element: String,
    pub reason: &'static str,
}

/// The two cameras of the robot (also a CLI value: `--camera base|wrist`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Camera {
    Base,
    Wrist,
}

impl Camera {
    pub const ALL: [Camera; 2] = [Camera::Base, Camera::Wrist];

    pub fn name(self) -> &'static str {
        match self {
            Camera::Base => "base",
            Camera::Wrist => "wrist",
        }
    }
}

impl fmt::Display for Camera {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Builds every key expression of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    robot: String,
}

/// One element of a key: non-empty, and only characters that carry no meaning in Zenoh key expressions
/// (no `/`, `*`, `$`, `#`, `?`), so a name can never widen a subscription by accident.
fn check_element(element: &str) -> Result<(), KeyError> {
    let err = |reason| KeyError {
        element: element.to_string(),
        reason,
    };
    if element.is_empty() {
        return Err(err("empty"));
    }
    if !element
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
    {
        return Err(err(
            "only ASCII letters, digits, '_', '-' and '.' are allowed",
        ));
    }
    Ok(())
}

impl Default for Keys {
    fn default() -> Self {
        Self {
            robot: DEFAULT_ROBOT.to_string(),
        }
    }
}

impl Keys {
    pub fn new(robot: &str) -> Result<Self, KeyError> {
        check_element(robot)?;
        Ok(Self {
            robot: robot.to_string(),
        })
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    /// `<robot>/<part>/<topic>`; `topic` may have several `/`-separated elements.
    pub fn topic(&self, part: &str, topic: &str) -> Result<String, KeyError> {
        check_element(part)?;
        for element in topic.split('/') {
            check_element(element)?;
        }
        Ok(format!("{}/{part}/{topic}", self.robot))
    }

    fn fixed(&self, part: &str, topic: &str) -> String {
        format!("{}/{part}/{topic}", self.robot)
    }

    pub fn camera_image(&self, camera: Camera) -> String {
        self.fixed("camera", &format!("{camera}/image"))
    }
    pub fn base_state(&self) -> String {
        self.fixed("base", "state")
    }
    /// Where controller `source` sends base commands: `<robot>/base/cmd/<source>`. The router lets only that
    /// identity (or one that speaks for it, `bus::acl::SPEAKS_FOR`) publish there, so over the default
    /// (authenticated) bus the key vouches for the command's `source` (docs/security.md).
    pub fn base_cmd_from(&self, source: &str) -> Result<String, KeyError> {
        self.named("base/cmd", source)
    }
    /// Every controller's base commands: `<robot>/base/cmd/*` (the daemon, the recorder).
    pub fn base_cmd_any(&self) -> String {
        format!("{}/base/cmd/*", self.robot)
    }
    pub fn arm_state(&self) -> String {
        self.fixed("arm", "state")
    }
    /// Where controller `source` sends arm commands: `<robot>/arm/cmd/<source>` (as [`Keys::base_cmd_from`]).
    pub fn arm_cmd_from(&self, source: &str) -> Result<String, KeyError> {
        self.named("arm/cmd", source)
    }
    /// Every controller's arm commands: `<robot>/arm/cmd/*`.
    pub fn arm_cmd_any(&self) -> String {
        format!("{}/arm/cmd/*", self.robot)
    }
    pub fn policy_chunk(&self) -> String {
        self.fixed("policy", "chunk")
    }
    pub fn policy_info(&self) -> String {
        self.fixed("policy", "info")
    }
    pub fn episode_event(&self) -> String {
        self.fixed("episode", "event")
    }
    pub fn sim_reset(&self) -> String {
        self.fixed("sim", "reset")
    }
    pub fn sim_judge(&self) -> String {
        self.fixed("sim", "judge")
    }
    pub fn sim_clock(&self) -> String {
        self.fixed("sim", "clock")
    }
    /// Lock-stepped nodes' answers to the simulated clock's ticks.
    pub fn sim_ack(&self) -> String {
        self.fixed("sim", "ack")
    }
    /// `<robot>/estop` (no part: it concerns every part).
    /// Engages the e-stop (anyone authenticated may).
    pub fn estop(&self) -> String {
        format!("{}/estop", self.robot)
    }
    /// Resets the e-stop: a key of its own, so the router's access control can grant it to operators
    /// alone (an engage and a reset cannot be told apart by a payload the router does not read).
    pub fn estop_reset(&self) -> String {
        format!("{}/estop/reset", self.robot)
    }
    /// Where `node` answers whether it holds the e-stop engaged: `<robot>/estop/state/<node>` (a node that
    /// starts asks them all, so a latch outlives a restart).
    pub fn estop_state(&self, node: &str) -> Result<String, KeyError> {
        check_element(node)?;
        Ok(format!("{}/estop/state/{node}", self.robot))
    }
    /// Every holder's answer: `<robot>/estop/state/*`.
    pub fn estop_state_any(&self) -> String {
        format!("{}/estop/state/*", self.robot)
    }
    /// `<part>/<name>` where `name` must be one key element (a node name, never a path).
    fn named(&self, part: &str, name: &str) -> Result<String, KeyError> {
        check_element(name)?;
        Ok(self.fixed(part, name))
    }
    /// `<robot>/status/<node>`.
    pub fn status(&self, node: &str) -> Result<String, KeyError> {
        self.named("status", node)
    }
    /// `<robot>/<node>/config` queryable.
    pub fn config(&self, node: &str) -> Result<String, KeyError> {
        check_element(node)?;
        Ok(self.fixed(node, "config"))
    }
    /// Low-level hardware topics served by the simulator or a driver: `<robot>/hw/<part>/<topic>`.
    pub fn hw(&self, part: &str, topic: &str) -> Result<String, KeyError> {
        check_element(part)?;
        self.topic("hw", &format!("{part}/{topic}"))
    }
    /// Liveliness token of a node: `<robot>/alive/<node>`.
    pub fn alive(&self, node: &str) -> Result<String, KeyError> {
        self.named("alive", node)
    }
    /// The controller a command key belongs to: its last element (`<robot>/arm/cmd/<source>`).
    pub fn command_source(key: &str) -> Option<&str> {
        key.rsplit_once('/').map(|(_, source)| source)
    }
    /// Every node's liveliness token: `<robot>/alive/*`.
    pub fn alive_any(&self) -> String {
        format!("{}/alive/*", self.robot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_robot_keys_match_the_spec() {
        let k = Keys::default();
        assert_eq!(k.camera_image(Camera::Wrist), "tidybot/camera/wrist/image");
        assert_eq!(k.camera_image(Camera::Base), "tidybot/camera/base/image");
        assert_eq!(k.base_state(), "tidybot/base/state");
        assert_eq!(
            k.base_cmd_from("teleop").unwrap(),
            "tidybot/base/cmd/teleop"
        );
        assert_eq!(k.base_cmd_any(), "tidybot/base/cmd/*");
        assert_eq!(k.arm_state(), "tidybot/arm/state");
        assert_eq!(k.arm_cmd_from("policy").unwrap(), "tidybot/arm/cmd/policy");
        assert_eq!(k.arm_cmd_any(), "tidybot/arm/cmd/*");
        assert_eq!(
            Keys::command_source("tidybot/arm/cmd/policy"),
            Some("policy")
        );
        assert!(k.arm_cmd_from("a/b").is_err(), "a source is one element");
        assert_eq!(k.policy_chunk(), "tidybot/policy/chunk");
        assert_eq!(k.episode_event(), "tidybot/episode/event");
        assert_eq!(k.estop(), "tidybot/estop");
        assert_eq!(k.alive("arm").unwrap(), "tidybot/alive/arm");
        assert_eq!(k.hw("arm", "joints").unwrap(), "tidybot/hw/arm/joints");
        assert_eq!(k.config("base").unwrap(), "tidybot/base/config");
    }

    #[test]
    fn robot_name_comes_from_config() {
        let k = Keys::new("bot-2").unwrap();
        assert_eq!(k.base_cmd_any(), "bot-2/base/cmd/*");
    }

    #[test]
    fn wildcards_and_separators_are_rejected() {
        for bad in ["", "a/b", "*", "**", "a$b", "x#", "q?", "has space"] {
            assert!(Keys::new(bad).is_err(), "{bad:?} accepted as a robot name");
        }
        let k = Keys::default();
        assert!(k.topic("arm", "a//b").is_err());
        assert!(k.alive("*").is_err());
        assert!(k.alive("a/b").is_err(), "a node name is one element");
        assert!(k.status("x/y").is_err());
        assert!(k.topic("ar*m", "state").is_err());
    }

    #[test]
    fn every_built_key_is_a_valid_zenoh_key_expression() {
        let k = Keys::default();
        for key in [
            k.camera_image(Camera::Base),
            k.estop(),
            k.estop_reset(),
            k.alive_any(),
            k.status("policy").unwrap(),
            k.sim_reset(),
        ] {
            zenoh::key_expr::KeyExpr::try_from(key.as_str()).unwrap();
        }
    }
}
