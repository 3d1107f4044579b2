//! The description of a session: its nodes in start order, the router first. It is plain data (JSON through
//! serde): `stack up SESSION --print` shows it, `stack up --plan FILE` runs an edited one, and every
//! evaluation writes the one it ran beside its logs.

use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionPlan {
    /// What it is (`robot`, `eval`).
    pub name: String,
    /// The loopback port its router listens on and its clients connect to.
    pub port: u16,
    /// In start order, the router first.
    pub nodes: Vec<NodeSpec>,
}

/// One process of a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeSpec {
    /// Its name on the bus (the liveliness token it announces), which also names its log.
    pub name: String,
    /// A binary of the workspace (built next to `stack`).
    pub binary: String,
    pub args: Vec<String>,
    /// The session's router: started first, the others once it accepts connections.
    #[serde(default)]
    pub router: bool,
    /// Whether the simulator waits for it at every tick (a member of `sim serve --lockstep`).
    #[serde(default)]
    pub lockstepped: bool,
    /// Whether it announces itself on the bus (the delay proxy relays bytes and has no node).
    #[serde(default = "announces_by_default")]
    pub announces: bool,
    /// The network namespace it runs in (the laptop's, with `--split-hosts`), if not this one.
    #[serde(default)]
    pub netns: Option<String>,
}

fn announces_by_default() -> bool {
    true
}

impl SessionPlan {
    /// The names the session's nodes announce on the bus: the session is up when all are alive.
    pub fn announced(&self) -> Vec<&str> {
        self.nodes
            .iter()
            .filter(|n| n.announces)
            .map(|n| n.name.as_str())
            .collect()
    }

    /// A plan that can be started: one router, first; names unique; binaries named, not paths (a plan file
    /// starts only the stack's own programs).
    pub fn validate(&self) -> Result<()> {
        match self.nodes.first() {
            Some(first) if first.router => {}
            Some(first) => bail!("the first node ({}) must be the router", first.name),
            None => bail!("the plan {} has no nodes", self.name),
        }
        if self.nodes.iter().filter(|n| n.router).count() != 1 {
            bail!("the plan {} has more than one router", self.name);
        }
        for (i, node) in self.nodes.iter().enumerate() {
            if self.nodes[..i].iter().any(|n| n.name == node.name) {
                bail!("two nodes are named {}", node.name);
            }
            let plain = !node.binary.is_empty()
                && node
                    .binary
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
            if !plain {
                bail!(
                    "node {}: binary {:?} is not the name of one of the stack's programs",
                    node.name,
                    node.binary
                );
            }
        }
        Ok(())
    }
}
