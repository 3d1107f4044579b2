//! A node's place in ROS 2's graph: its own liveliness token, and one for each publisher and subscription it
//! declares, so `ros2 node list` / `ros2 topic list` show them. Zenoh withdraws them with the session.

use std::sync::atomic::{AtomicU64, Ordering};

use zenoh::liveliness::LivelinessToken;
use zenoh::Wait;

use super::graph::{gid_of, EntityKind, NodeInfo, QosProfile};
use super::names::{data_key_with_hash, dds_type_name, topic_name};
use super::Ros2;
use crate::error::BusError;
use crate::pubsub::meta::new_source_id;

pub struct GraphNode {
    ros2: Ros2,
    info: NodeInfo,
    session: zenoh::Session,
    /// rmw_zenoh numbers a context's entities from one counter; the node is 0.
    next_entity: AtomicU64,
    _token: LivelinessToken,
}

/// An endpoint's token (held as long as the endpoint) and the GID its samples carry.
pub struct Endpoint {
    pub gid: [u8; 16],
    _token: Option<LivelinessToken>,
}

impl Endpoint {
    /// An endpoint outside ROS 2's graph (our own key format), known by `gid` alone.
    pub fn unlisted(gid: [u8; 16]) -> Self {
        Self { gid, _token: None }
    }
}

fn declare_token(session: &zenoh::Session, token: &str) -> Result<LivelinessToken, BusError> {
    session
        .liveliness()
        .declare_token(token.to_string())
        .wait()
        .map_err(|e| BusError::zenoh("declare liveliness token", token, e))
}

impl GraphNode {
    /// Node `name` in namespace `/<robot>`.
    pub fn declare(
        session: &zenoh::Session,
        ros2: Ros2,
        robot: &str,
        name: &str,
    ) -> Result<Self, BusError> {
        let info = NodeInfo {
            domain: ros2.domain,
            zid: session.zid().to_string(),
            node_id: 0,
            enclave: "/".to_string(),
            namespace: format!("/{robot}"),
            name: name.to_string(),
        };
        let token = declare_token(session, &info.node_token())?;
        Ok(Self {
            ros2,
            info,
            session: session.clone(),
            next_entity: AtomicU64::new(1),
            _token: token,
        })
    }

    /// Declares an endpoint on `key` in the graph and says where its samples of `type_name` travel (the
    /// data key). A key with wildcards (a subscription to every source of a command) is no ROS 2 topic: it
    /// gets a GID but no token.
    fn endpoint(
        &self,
        kind: EntityKind,
        key: &str,
        type_name: &str,
        qos: &QosProfile,
    ) -> Result<(String, Endpoint), BusError> {
        let hash =
            crate::msg::ros2_type_hash(type_name).map_err(|e| BusError::Ros2(e.to_string()))?;
        let id = self.next_entity.fetch_add(1, Ordering::Relaxed);
        let token = self.info.topic_token(
            id,
            kind,
            &topic_name(key),
            &dds_type_name(type_name),
            &hash,
            qos,
        );
        let wildcard = key.split('/').any(|element| element.contains('*'));
        let endpoint = Endpoint {
            gid: gid_of(&token),
            _token: (!wildcard)
                .then(|| declare_token(&self.session, &token))
                .transpose()?,
        };
        Ok((
            data_key_with_hash(self.ros2.domain, key, type_name, &hash),
            endpoint,
        ))
    }
}

/// Where a publisher or subscription of `type_name` on our `key` travels and the GID its samples carry: in
/// ROS 2 mode (`graph`) the data key and a graph endpoint (`qos` says what ROS 2 tools read of it), else our
/// key and a random GID.
pub fn wire(
    graph: Option<&GraphNode>,
    kind: EntityKind,
    key: &str,
    type_name: &str,
    qos: impl FnOnce() -> QosProfile,
) -> Result<(String, Endpoint), BusError> {
    match graph {
        None => Ok((key.to_string(), Endpoint::unlisted(new_source_id()))),
        Some(g) => g.endpoint(kind, key, type_name, &qos()),
    }
}
