//! Liveliness: each node holds a token `<robot>/alive/<node>`; Zenoh withdraws it when the process dies or its
//! session closes, which is how a daemon notices that whoever commands it is gone.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use zenoh::sample::{Sample, SampleKind};
use zenoh::Wait;

use crate::error::BusError;
use crate::pubsub::Delivery;

/// Held while the node is alive; dropping it withdraws the token.
pub struct AliveToken {
    _token: zenoh::liveliness::LivelinessToken,
    pub key: String,
}

impl AliveToken {
    pub(crate) fn declare(session: &zenoh::Session, key: &str) -> Result<Self, BusError> {
        let token = session
            .liveliness()
            .declare_token(key.to_string())
            .wait()
            .map_err(|e| BusError::zenoh("declare liveliness token", key, e))?;
        Ok(Self {
            _token: token,
            key: key.to_string(),
        })
    }
}

/// A node appearing or disappearing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AliveEvent {
    /// The last key element: the node's name.
    pub node: String,
    pub alive: bool,
}

#[derive(Default)]
struct AliveSet {
    nodes: Mutex<BTreeSet<String>>,
    changed: std::sync::Condvar,
}

/// Tracks which nodes are alive under a key expression (e.g. `<robot>/alive/*`).
pub struct AliveWatch {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    set: Arc<AliveSet>,
    events: Arc<crate::pubsub::Inbox<AliveEvent>>,
}

impl AliveWatch {
    pub(crate) fn declare(session: &zenoh::Session, key_expr: &str) -> Result<Self, BusError> {
        let set = Arc::new(AliveSet::default());
        let events = Arc::new(crate::pubsub::Inbox::new(Delivery::Latest(1024)));
        let (s, ev) = (set.clone(), events.clone());
        let subscriber = session
            .liveliness()
            .declare_subscriber(key_expr.to_string())
            // Tokens that existed before we subscribed are reported too.
            .history(true)
            .callback(move |sample: Sample| {
                let key = sample.key_expr().as_str();
                let node = key.rsplit('/').next().unwrap_or(key).to_string();
                let alive = sample.kind() == SampleKind::Put;
                let mut nodes = s.nodes.lock().unwrap_or_else(|p| p.into_inner());
                let changed = if alive {
                    nodes.insert(node.clone())
                } else {
                    nodes.remove(&node)
                };
                drop(nodes);
                s.changed.notify_all();
                if changed {
                    ev.push(AliveEvent { node, alive });
                }
            })
            .wait()
            .map_err(|e| BusError::zenoh("declare liveliness subscriber", key_expr, e))?;
        Ok(Self {
            _subscriber: subscriber,
            set,
            events,
        })
    }

    pub fn is_alive(&self, node: &str) -> bool {
        self.alive_nodes().contains(node)
    }

    pub fn alive_nodes(&self) -> BTreeSet<String> {
        self.set
            .nodes
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Waits until `node` is alive (`alive = true`) or gone (`false`); false on timeout.
    pub fn wait_for(&self, node: &str, alive: bool, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut nodes = self.set.nodes.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if nodes.contains(node) == alive {
                return true;
            }
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                return false;
            };
            nodes = self
                .set
                .changed
                .wait_timeout(nodes, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// The next join or leave, in order.
    pub fn next_event(&self, timeout: Duration) -> Option<AliveEvent> {
        self.events.recv_timeout(timeout)
    }
}
