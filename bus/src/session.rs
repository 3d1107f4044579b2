//! Opening Zenoh sessions that stay on the network we mean: by default a peer on loopback with explicit
//! endpoints, multicast scouting and gossip off. A JSON5 Zenoh config file or flags point a process at a
//! router (`zenohd`) or a remote peer for laptop <-> robot.

use std::path::PathBuf;

use crate::keys::{Keys, DEFAULT_ROBOT};

/// Zenoh's session modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Mode {
    #[default]
    Peer,
    Client,
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("zenoh config file {path}: {reason}")]
    ConfigFile { path: PathBuf, reason: String },
    #[error("zenoh config `{key}`: {reason}")]
    ConfigValue { key: &'static str, reason: String },
    #[error("endpoint `{0}` must look like `tcp/127.0.0.1:7447`")]
    BadEndpoint(String),
    #[error("cannot open the zenoh session: {0}")]
    Open(String),
    #[error("TLS identity: {0}")]
    Identity(#[from] crate::pki::PkiError),
    #[error("--pki needs an identity to authenticate as (--identity NAME)")]
    NoIdentity,
}

/// How a process joins the bus. Also a set of CLI flags (`#[command(flatten)]`), shared by every binary.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct SessionConfig {
    /// Robot name: the first element of every key expression.
    #[arg(long, default_value = DEFAULT_ROBOT, env = "TIDYBOT_ROBOT")]
    pub robot: String,
    /// A Zenoh JSON5 config file (e.g. to reach a `zenohd` router); flags below override its values.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    pub config_file: Option<PathBuf>,
    /// Session mode (default `peer`, or the config file's).
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Listen endpoint, repeatable (default `tcp/127.0.0.1:0` without a config file).
    #[arg(long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Endpoint of a peer or router to connect to, repeatable.
    #[arg(long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Allow UDP multicast scouting (off unless asked for, also when a config file turns it on).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// Let peers learn about each other through gossip (off unless asked for).
    #[arg(long)]
    pub gossip: bool,
    /// The robot's PKI directory (`stack pki init`): with it, every link is TLS with mutual certificate
    /// authentication (`tcp/` endpoints are upgraded to `tls/`), as identity `--identity`.
    #[arg(long, value_name = "DIR", env = "TIDYBOT_PKI")]
    pub pki: Option<PathBuf>,
    /// The identity to authenticate as, issued in `--pki` (default: the node's own name).
    #[arg(long, value_name = "NAME")]
    pub identity: Option<String>,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            robot: DEFAULT_ROBOT.to_string(),
            config_file: None,
            mode: None,
            listen: Vec::new(),
            connect: Vec::new(),
            multicast_scouting: false,
            gossip: false,
            // As the `--pki` flag reads it: sessions a program opens itself (an operator, a test's
            // client) go secure together with the processes it starts.
            pki: std::env::var_os("TIDYBOT_PKI").map(PathBuf::from),
            identity: None,
        }
    }
}

/// The listen endpoint used when nothing else is said: loopback, a port the OS picks.
pub const LOOPBACK_ANY_PORT: &str = "tcp/127.0.0.1:0";

pub fn loopback_endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

fn check_endpoint(endpoint: &str) -> Result<(), SessionError> {
    // protocol/address, e.g. tcp/127.0.0.1:7447 or tcp/[::1]:7447; zenoh checks the rest when it opens.
    let ok = endpoint
        .split_once('/')
        .is_some_and(|(proto, addr)| !proto.is_empty() && addr.contains(':'));
    if ok {
        Ok(())
    } else {
        Err(SessionError::BadEndpoint(endpoint.to_string()))
    }
}

fn json_string(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("a list of strings serialises")
}

impl SessionConfig {
    /// A peer listening on `tcp/127.0.0.1:port`.
    pub fn listening_on(port: u16) -> Self {
        Self {
            listen: vec![loopback_endpoint(port)],
            ..Self::default()
        }
    }

    /// A peer connecting to `tcp/127.0.0.1:port` (and listening on an OS-chosen loopback port).
    pub fn connecting_to(port: u16) -> Self {
        Self {
            connect: vec![loopback_endpoint(port)],
            ..Self::default()
        }
    }

    /// A router on `tcp/127.0.0.1:port`: the robot's hub, routing between its clients.
    pub fn router_on(port: u16) -> Self {
        Self {
            mode: Some(Mode::Router),
            ..Self::listening_on(port)
        }
    }

    /// A client of the router on `tcp/127.0.0.1:port`.
    pub fn client_of(port: u16) -> Self {
        Self {
            mode: Some(Mode::Client),
            ..Self::connecting_to(port)
        }
    }

    pub fn keys(&self) -> Result<Keys, crate::keys::KeyError> {
        Keys::new(&self.robot)
    }

    /// The Zenoh config this describes, authenticating (with `pki`) as `--identity`.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, SessionError> {
        self.zenoh_config_as(None)
    }

    /// The identity to authenticate as, where this session uses TLS: `--identity`, else `node`.
    fn tls_identity(
        &self,
        node: Option<&str>,
    ) -> Result<Option<crate::pki::Identity>, SessionError> {
        let Some(dir) = &self.pki else {
            return Ok(None);
        };
        let name = self
            .identity
            .as_deref()
            .or(node)
            .ok_or(SessionError::NoIdentity)?;
        Ok(Some(crate::pki::Pki::open(dir)?.identity(name)?))
    }

    /// The Zenoh config for node `node` (its identity, unless `--identity` names another).
    pub fn zenoh_config_as(&self, node: Option<&str>) -> Result<zenoh::Config, SessionError> {
        let identity = self.tls_identity(node)?;
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| SessionError::ConfigFile {
                path: path.clone(),
                reason: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        let mut set = |key: &'static str, json: String| {
            config
                .insert_json5(key, &json)
                .map_err(|e| SessionError::ConfigValue {
                    key,
                    reason: e.to_string(),
                })
        };
        let from_file = self.config_file.is_some();
        if let Some(mode) = self.mode.or((!from_file).then_some(Mode::Peer)) {
            set("mode", format!("\"{}\"", mode.as_str()))?;
        }
        for endpoint in self.listen.iter().chain(&self.connect) {
            check_endpoint(endpoint)?;
        }
        // With an identity every link is TLS: the same addresses, another protocol.
        let secure = |endpoints: &[String]| -> Vec<String> {
            endpoints
                .iter()
                .map(|e| match (&identity, e.strip_prefix("tcp/")) {
                    (Some(_), Some(address)) => format!("tls/{address}"),
                    _ => e.clone(),
                })
                .collect()
        };
        if !self.listen.is_empty() {
            set("listen/endpoints", json_list(&secure(&self.listen)))?;
        } else if !from_file {
            // Zenoh's default listens on every interface (tcp/[::]:0); ours is loopback only.
            set(
                "listen/endpoints",
                json_list(&secure(&[LOOPBACK_ANY_PORT.to_string()])),
            )?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", json_list(&secure(&self.connect)))?;
        }
        if let Some(id) = &identity {
            let path = |p: &std::path::Path| json_string(&p.display().to_string());
            for (key, value) in [
                (
                    "transport/link/tls/root_ca_certificate",
                    path(&id.ca_certificate),
                ),
                (
                    "transport/link/tls/listen_certificate",
                    path(&id.certificate),
                ),
                (
                    "transport/link/tls/listen_private_key",
                    path(&id.private_key),
                ),
                (
                    "transport/link/tls/connect_certificate",
                    path(&id.certificate),
                ),
                (
                    "transport/link/tls/connect_private_key",
                    path(&id.private_key),
                ),
                // Both ends show a certificate of the robot's CA.
                ("transport/link/tls/enable_mtls", "true".to_string()),
                // Nodes are known by their certificate's common name, not by a host name.
                (
                    "transport/link/tls/verify_name_on_connect",
                    "false".to_string(),
                ),
            ] {
                set(key, value)?;
            }
            // The robot's router admits each identity to what its role may do, nothing else.
            if self.mode == Some(Mode::Router) {
                let dir = self.pki.as_ref().expect("an identity comes from a PKI");
                let identities = crate::pki::Pki::open(dir)?.identities()?;
                let acl = crate::acl::access_control(&self.robot, &identities);
                set("access_control", acl.to_string())?;
            }
        }
        // Always written, whatever a config file says: multicast scouting would send UDP to 224.0.0.224.
        set(
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        set("scouting/gossip/enabled", self.gossip.to_string())?;
        Ok(config)
    }

    pub fn open(&self) -> Result<zenoh::Session, SessionError> {
        self.open_as(None)
    }

    /// Opens the session of node `node` (its identity, with `--pki`).
    pub fn open_as(&self, node: Option<&str>) -> Result<zenoh::Session, SessionError> {
        use zenoh::Wait;
        let config = self.zenoh_config_as(node)?;
        zenoh::open(config)
            .wait()
            .map_err(|e| SessionError::Open(e.to_string()))
    }
}

/// A free TCP port on loopback, for tests and launchers: bind port 0, read it, let it go.
pub fn free_loopback_port() -> std::io::Result<u16> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?.port())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(config: &zenoh::Config, key: &str) -> serde_json::Value {
        serde_json::from_str(&config.get_json(key).unwrap()).unwrap()
    }

    #[test]
    fn default_session_never_scouts_and_listens_on_loopback_only() {
        let c = SessionConfig::default().zenoh_config().unwrap();
        assert_eq!(get(&c, "scouting/multicast/enabled"), false);
        assert_eq!(get(&c, "scouting/gossip/enabled"), false);
        assert_eq!(get(&c, "mode"), "peer");
        let listen = get(&c, "listen/endpoints").to_string();
        assert_eq!(listen, r#"["tcp/127.0.0.1:0"]"#);
    }

    #[test]
    fn explicit_endpoints_are_used() {
        let mut cfg = SessionConfig::connecting_to(7501);
        cfg.listen = vec![loopback_endpoint(7502)];
        let c = cfg.zenoh_config().unwrap();
        assert_eq!(
            get(&c, "connect/endpoints").to_string(),
            r#"["tcp/127.0.0.1:7501"]"#
        );
        assert_eq!(
            get(&c, "listen/endpoints").to_string(),
            r#"["tcp/127.0.0.1:7502"]"#
        );
    }

    #[test]
    fn a_config_file_cannot_turn_multicast_on_by_itself() {
        let dir = std::env::temp_dir().join(format!("bus-session-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("router.json5");
        std::fs::write(
            &path,
            r#"{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7447"] },
                 scouting: { multicast: { enabled: true } } }"#,
        )
        .unwrap();
        let cfg = SessionConfig {
            config_file: Some(path),
            ..SessionConfig::default()
        };
        let c = cfg.zenoh_config().unwrap();
        assert_eq!(get(&c, "mode"), "client");
        assert_eq!(get(&c, "scouting/multicast/enabled"), false);
        assert_eq!(
            get(&c, "connect/endpoints").to_string(),
            r#"["tcp/127.0.0.1:7447"]"#
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let missing = SessionConfig {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..SessionConfig::default()
        };
        assert!(matches!(
            missing.zenoh_config(),
            Err(SessionError::ConfigFile { .. })
        ));
        let bad = SessionConfig {
            connect: vec!["localhost".into()],
            ..SessionConfig::default()
        };
        assert!(matches!(
            bad.zenoh_config(),
            Err(SessionError::BadEndpoint(_))
        ));
    }
}
