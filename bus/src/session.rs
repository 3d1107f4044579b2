//! Opening Zenoh sessions that stay on the network we mean: by default a peer on loopback with explicit
//! endpoints, multicast scouting and gossip off, every link mutual TLS ([`crate::security`]). A JSON5 Zenoh
//! config file or flags point a process at a router (`zenohd`) or a remote peer for laptop <-> robot.

use std::path::PathBuf;

use crate::keys::{Keys, DEFAULT_ROBOT};
use crate::security::{self, LinkSecurity};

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

/// Why a session could not be configured or opened (defined with the bus's other errors).
pub use crate::error::SessionError;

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
    /// How long a client keeps trying to reach its router when it opens (ms), before it gives up with an
    /// error: a laptop's policy started while the robot's router (or the link to it) is still coming up
    /// waits for it. 0: one try.
    #[arg(long, value_name = "MS", default_value_t = DEFAULT_CONNECT_TIMEOUT_MS)]
    pub connect_timeout_ms: u64,
    /// Allow UDP multicast scouting (off unless asked for, also when a config file turns it on).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// Let peers learn about each other through gossip (off unless asked for).
    #[arg(long)]
    pub gossip: bool,
    /// The robot's PKI directory (`stack pki init`; default: `~/.local/share/tidybot/pki`, made on first
    /// use when every endpoint is on this machine). Every link is TLS with mutual certificate
    /// authentication (`tcp/` endpoints are upgraded to `tls/`), as identity `--identity`.
    #[arg(long, value_name = "DIR", env = "TIDYBOT_PKI")]
    pub pki: Option<PathBuf>,
    /// Plain TCP without authentication: any process that reaches the bus can drive the robot. Refused
    /// for an endpoint off loopback. Wins over `--pki` (and `TIDYBOT_PKI`): a launcher that says
    /// `--insecure` to its children must not be contradicted by their environment.
    #[arg(long, env = "TIDYBOT_INSECURE", value_parser = clap::builder::FalseyValueParser::new())]
    pub insecure: bool,
    /// The identity to authenticate as, issued in `--pki` (default: the node's own name).
    #[arg(long, value_name = "NAME")]
    pub identity: Option<String>,
    /// Speak rmw_zenoh's format: topics on ROS 2 key expressions, in ROS 2's graph (`ros2 topic list`),
    /// so ROS 2 nodes on `rmw_zenoh_cpp` and ours read each other. Every process of a robot must agree.
    #[arg(long, env = "TIDYBOT_ROS2", value_parser = clap::builder::FalseyValueParser::new())]
    pub ros2: bool,
    /// The ROS 2 domain with `--ros2`.
    #[arg(
        long = "ros-domain",
        value_name = "N",
        env = "ROS_DOMAIN_ID",
        default_value_t = 0
    )]
    pub ros_domain: u32,
}

impl Default for SessionConfig {
    fn default() -> Self {
        Self {
            robot: DEFAULT_ROBOT.to_string(),
            config_file: None,
            mode: None,
            listen: Vec::new(),
            connect: Vec::new(),
            connect_timeout_ms: DEFAULT_CONNECT_TIMEOUT_MS,
            multicast_scouting: false,
            gossip: false,
            // As the `--pki` flag reads it: sessions a program opens itself (an operator, a test's
            // client) go secure together with the processes it starts.
            pki: std::env::var_os("TIDYBOT_PKI").map(PathBuf::from),
            insecure: std::env::var("TIDYBOT_INSECURE").is_ok_and(|v| truthy(&v)),
            identity: None,
            ros2: std::env::var("TIDYBOT_ROS2").is_ok_and(|v| truthy(&v)),
            ros_domain: std::env::var("ROS_DOMAIN_ID")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
        }
    }
}

/// As the flags read their environment variables (clap's `FalseyValueParser`): anything but an empty value,
/// 0, false, no, off, n, f.
fn truthy(value: &str) -> bool {
    !matches!(
        value.to_ascii_lowercase().as_str(),
        "" | "0" | "false" | "no" | "off" | "n" | "f"
    )
}

/// [`SessionConfig::connect_timeout_ms`] unless a flag says otherwise.
pub const DEFAULT_CONNECT_TIMEOUT_MS: u64 = 10_000;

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

    /// A plain-TCP session (`--insecure`): for tests of the bus's own mechanics on loopback.
    pub fn insecure(mut self) -> Self {
        self.insecure = true;
        self.pki = None;
        self
    }

    /// ROS 2 mode, if `--ros2`.
    pub fn ros2(&self) -> Option<crate::ros2::Ros2> {
        self.ros2.then_some(crate::ros2::Ros2 {
            domain: self.ros_domain,
        })
    }

    /// Authenticating with the PKI in `dir`.
    pub fn with_pki(mut self, dir: impl Into<PathBuf>) -> Self {
        self.pki = Some(dir.into());
        self.insecure = false;
        self
    }

    /// The Zenoh config for node `node` (its identity, unless `--identity` names another).
    pub fn zenoh_config_as(&self, node: Option<&str>) -> Result<zenoh::Config, SessionError> {
        let mut config = match &self.config_file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| SessionError::ConfigFile {
                path: path.clone(),
                reason: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        let set = |config: &mut zenoh::Config, key: &'static str, json: String| {
            config
                .insert_json5(key, &json)
                .map_err(|e| SessionError::ConfigValue {
                    key,
                    reason: e.to_string(),
                })
        };
        let from_file = self.config_file.is_some();
        if let Some(mode) = self.mode.or((!from_file).then_some(Mode::Peer)) {
            set(&mut config, "mode", format!("\"{}\"", mode.as_str()))?;
        }
        for endpoint in self.listen.iter().chain(&self.connect) {
            check_endpoint(endpoint)?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", json_list(&self.listen))?;
        } else if !from_file {
            // Zenoh's default listens on every interface (tcp/[::]:0); ours is loopback only.
            set(
                &mut config,
                "listen/endpoints",
                json_list(&[LOOPBACK_ANY_PORT.to_string()]),
            )?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", json_list(&self.connect))?;
        }
        if self.mode == Some(Mode::Client) {
            // Zenoh's client tries once and fails; retried every 0.1 s (up to 1 s apart) until the timeout.
            set(
                &mut config,
                "connect/timeout_ms",
                self.connect_timeout_ms.to_string(),
            )?;
            set(
                &mut config,
                "connect/retry",
                r#"{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }"#
                    .to_string(),
            )?;
        }
        let name = self.identity.as_deref().or(node);
        let endpoints = security::endpoints_of(&config);
        let link = match name {
            // A nameless session can only be plain (and `resolve` still refuses that off loopback).
            None if !self.insecure => return Err(SessionError::NoIdentity),
            None => security::resolve(true, None, &self.robot, "", &endpoints)?,
            Some(name) => security::resolve(
                self.insecure,
                self.pki.as_deref(),
                &self.robot,
                name,
                &endpoints,
            )?,
        };
        if let LinkSecurity::Tls { identity, pki } = &link {
            // Every link is TLS: the same addresses, another protocol.
            for key in ["listen/endpoints", "connect/endpoints"] {
                if let Some(value) = config
                    .get_json(key)
                    .ok()
                    .and_then(|j| serde_json::from_str::<serde_json::Value>(&j).ok())
                {
                    set(&mut config, key, security::upgrade(value).to_string())?;
                }
            }
            for (key, value) in security::tls_settings(identity) {
                set(&mut config, key, value)?;
            }
            // The robot's router admits each identity to what its role may do, nothing else.
            if self.mode == Some(Mode::Router) {
                let acl =
                    crate::acl::access_control(&self.keys()?, &pki.identities()?, self.ros2())?;
                set(&mut config, "access_control", acl.to_string())?;
                // Its own admin space tells it what the access control refused (`crate::refusals`);
                // no peer may query it (the access control admits no query on `@/**`).
                set(&mut config, "adminspace/enabled", "true".to_string())?;
            }
        }
        // Always written, whatever a config file says: multicast scouting would send UDP to 224.0.0.224.
        set(
            &mut config,
            "scouting/multicast/enabled",
            self.multicast_scouting.to_string(),
        )?;
        set(
            &mut config,
            "scouting/gossip/enabled",
            self.gossip.to_string(),
        )?;
        Ok(config)
    }

    pub fn open(&self) -> Result<zenoh::Session, SessionError> {
        self.open_as(None)
    }

    /// Opens the session of node `node` (its identity, with `--pki`).
    pub fn open_as(&self, node: Option<&str>) -> Result<zenoh::Session, SessionError> {
        Ok(self.open_enforcing(node)?.0)
    }

    /// As [`SessionConfig::open_as`], and whether the session is a router enforcing access control.
    pub(crate) fn open_enforcing(
        &self,
        node: Option<&str>,
    ) -> Result<(zenoh::Session, bool), SessionError> {
        use zenoh::Wait;
        let config = self.zenoh_config_as(node)?;
        let enforcing = config
            .get_json("access_control/enabled")
            .is_ok_and(|v| v == "true");
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| SessionError::Open(e.to_string()))?;
        Ok((session, enforcing))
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
        let c = SessionConfig::default().insecure().zenoh_config().unwrap();
        assert_eq!(get(&c, "scouting/multicast/enabled"), false);
        assert_eq!(get(&c, "scouting/gossip/enabled"), false);
        assert_eq!(get(&c, "mode"), "peer");
        let listen = get(&c, "listen/endpoints").to_string();
        assert_eq!(listen, r#"["tcp/127.0.0.1:0"]"#);
    }

    #[test]
    fn explicit_endpoints_are_used() {
        let mut cfg = SessionConfig::connecting_to(7501).insecure();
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
            ..SessionConfig::default().insecure()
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
            ..SessionConfig::default().insecure()
        };
        assert!(matches!(
            bad.zenoh_config(),
            Err(SessionError::BadEndpoint(_))
        ));
        let remote_plain = SessionConfig {
            connect: vec!["tcp/192.168.1.20:7447".into()],
            ..SessionConfig::default().insecure()
        };
        let err = remote_plain.zenoh_config().unwrap_err().to_string();
        assert!(err.contains("loopback only"), "{err}");
    }

    #[test]
    fn with_a_pki_every_link_is_mutual_tls_and_a_router_gets_access_control() {
        let dir = tempfile::tempdir().unwrap();
        let pki = crate::pki::Pki::provision_local(&dir.path().join("pki"), "tidybot").unwrap();
        let router = SessionConfig::router_on(7447).with_pki(pki.dir());
        let c = router.zenoh_config_as(Some("sim")).unwrap();
        assert_eq!(
            get(&c, "listen/endpoints").to_string(),
            r#"["tls/127.0.0.1:7447"]"#
        );
        assert_eq!(get(&c, "transport/link/tls/enable_mtls"), true);
        assert_eq!(get(&c, "access_control/default_permission"), "deny");
        let client = SessionConfig::client_of(7447).with_pki(pki.dir());
        let c = client.zenoh_config_as(Some("arm")).unwrap();
        assert_eq!(
            get(&c, "connect/endpoints").to_string(),
            r#"["tls/127.0.0.1:7447"]"#
        );
        assert_eq!(
            get(&c, "access_control/enabled"),
            false,
            "clients enforce nothing"
        );
        let err = client.zenoh_config_as(Some("nobody")).unwrap_err();
        assert!(err.to_string().contains("no identity `nobody`"), "{err}");
        assert!(matches!(
            client.zenoh_config(),
            Err(SessionError::NoIdentity)
        ));
    }
}
