//! The liveliness tokens of ROS 2's graph as rmw_zenoh writes them (`Entity::Entity`, `qos_to_keyexpr` and
//! `mangle_name` in `liveliness_utils.cpp`; the default profile of `qos.cpp`), and the GID it derives from
//! each: what `ros2 node list` and `ros2 topic list` read.
//!
//! `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`,
//! every name with `/` written `%`.

/// The admin space of graph tokens.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// Every token of one domain, as rmw_zenoh subscribes to them (`subscription_token`).
pub fn graph_key(domain: u32) -> String {
    format!("{ADMIN_SPACE}/{domain}/**")
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
}

impl EntityKind {
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// The values of rmw's QoS enums (`rmw/types.h`) that our endpoints use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    Reliable = 1,
    BestEffort = 2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    TransientLocal = 1,
    Volatile = 2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum History {
    KeepLast = 1,
    KeepAll = 2,
}

/// A QoS profile with deadline, lifespan and liveliness at rmw_zenoh's defaults (infinite, automatic):
/// our endpoints set none of those.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QosProfile {
    pub reliability: Reliability,
    pub durability: Durability,
    pub history: History,
    pub depth: usize,
}

impl QosProfile {
    /// rmw_zenoh's default profile, against which a token writes only what differs.
    pub const DEFAULT: QosProfile = QosProfile {
        reliability: Reliability::Reliable,
        durability: Durability::Volatile,
        history: History::KeepLast,
        depth: 42,
    };

    /// `<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>`,
    /// each field empty where it equals [`QosProfile::DEFAULT`].
    pub fn token_part(&self) -> String {
        let d = Self::DEFAULT;
        let differs = |same: bool, value: usize| {
            if same {
                String::new()
            } else {
                value.to_string()
            }
        };
        format!(
            "{}:{}:{},{}:,:,:,,",
            differs(self.reliability == d.reliability, self.reliability as usize),
            differs(self.durability == d.durability, self.durability as usize),
            differs(self.history == d.history, self.history as usize),
            differs(self.depth == d.depth, self.depth),
        )
    }
}

/// `/` written `%` (a token holds no empty chunk; an empty namespace `/` is `%`).
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// Who a node is in the graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    pub domain: u32,
    /// The Zenoh session id, as Zenoh prints it.
    pub zid: String,
    pub node_id: u64,
    /// The SROS 2 enclave (`/` for none).
    pub enclave: String,
    /// `/` or `/<robot>`.
    pub namespace: String,
    pub name: String,
}

impl NodeInfo {
    fn prefix(&self, entity_id: u64, kind: EntityKind) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            kind.code(),
            mangle(&self.enclave),
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's own token (its entity id is its node id).
    pub fn node_token(&self) -> String {
        self.prefix(self.node_id, EntityKind::Node)
    }

    /// A publisher's or subscription's token: `topic` is the ROS 2 name (`/tidybot/arm/state`), `dds_type`
    /// and `hash` as in the data key.
    pub fn topic_token(
        &self,
        entity_id: u64,
        kind: EntityKind,
        topic: &str,
        dds_type: &str,
        hash: &str,
        qos: &QosProfile,
    ) -> String {
        format!(
            "{}/{}/{}/{}/{}",
            self.prefix(entity_id, kind),
            mangle(topic),
            mangle(dds_type),
            mangle(hash),
            qos.token_part()
        )
    }
}

/// rmw_zenoh's GID of an entity: XXH3-128 of its token, the low 64 bits then the high 64, each little endian.
pub fn gid_of(token: &str) -> [u8; 16] {
    let hash = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut gid = [0u8; 16];
    gid[..8].copy_from_slice(&(hash as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((hash >> 64) as u64).to_le_bytes());
    gid
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn qos_parts_write_only_what_differs_from_the_default() {
        let keep_last = |depth| QosProfile {
            depth,
            ..QosProfile::DEFAULT
        };
        assert_eq!(QosProfile::DEFAULT.token_part(), "::,:,:,:,,");
        assert_eq!(keep_last(10).token_part(), "::,10:,:,:,,");
        let sensor = QosProfile {
            reliability: Reliability::BestEffort,
            durability: Durability::TransientLocal,
            history: History::KeepAll,
            depth: 5,
        };
        assert_eq!(sensor.token_part(), "2:1:2,5:,:,:,,");
    }

    #[test]
    fn the_gid_is_the_xxh3_128_of_the_token_low_half_first() {
        // XXH3-128 of the empty input is 99aa06d3014798d86001c324468d497f (the reference implementation's
        // test vector, high half first).
        let gid = gid_of("");
        assert_eq!(&gid[..8], &0x6001_c324_468d_497fu64.to_le_bytes());
        assert_eq!(&gid[8..], &0x99aa_06d3_0147_98d8u64.to_le_bytes());
        assert_ne!(gid_of("a"), gid_of("b"));
    }
}
