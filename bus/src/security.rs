//! How a session secures its links. By default every link is mutual TLS with an identity from the robot's
//! PKI ([`crate::pki`]): `--pki DIR` names the directory, else the default one ([`default_pki_dir`]), which a
//! process makes on first use when everything it talks to is on this machine (the all-on-one-machine case:
//! the README's commands just work). Plain TCP only with `--insecure`, and only on loopback: anyone who can
//! reach a plain-TCP router can drive the robot.

use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::Once;

use crate::error::SessionError;
use crate::pki::{Identity, Pki};

/// What a session's links will be.
#[derive(Debug, Clone)]
pub enum LinkSecurity {
    /// Plain TCP (`--insecure`), loopback only.
    Plain,
    /// Mutual TLS as `identity`, from `pki` (where a router finds the roles it admits its clients by; a
    /// laptop's copy may hold only `ca.pem` and its own identity).
    Tls { identity: Identity, pki: Pki },
}

/// `$TIDYBOT_HOME/pki`, else `$XDG_DATA_HOME/tidybot/pki`, else `~/.local/share/tidybot/pki`.
pub fn default_pki_dir() -> Result<PathBuf, SessionError> {
    let non_empty = |var: &str| std::env::var_os(var).filter(|v| !v.is_empty());
    if let Some(home) = non_empty("TIDYBOT_HOME") {
        return Ok(PathBuf::from(home).join("pki"));
    }
    if let Some(data) = non_empty("XDG_DATA_HOME") {
        return Ok(PathBuf::from(data).join("tidybot").join("pki"));
    }
    match non_empty("HOME") {
        Some(home) => Ok(PathBuf::from(home).join(".local/share/tidybot/pki")),
        None => Err(SessionError::NoPkiDir),
    }
}

/// Whether `endpoint` (`proto/address:port`, maybe with `?config` or `#metadata`) is on this machine.
pub fn is_loopback(endpoint: &str) -> bool {
    let Some((_, address)) = endpoint.split_once('/') else {
        return false;
    };
    let address = address.split(['?', '#']).next().unwrap_or_default();
    if let Ok(socket) = address.parse::<SocketAddr>() {
        return socket.ip().is_loopback();
    }
    match address.rsplit_once(':') {
        Some((host, _port)) => {
            host == "localhost"
                || host
                    .trim_matches(['[', ']'])
                    .parse::<IpAddr>()
                    .is_ok_and(|ip| ip.is_loopback())
        }
        None => false,
    }
}

/// The endpoints a zenoh config listens and connects on, in its mode (an endpoints value is a list, or a
/// map of lists by mode).
pub fn endpoints_of(config: &zenoh::Config) -> Vec<String> {
    use serde_json::Value;
    let read =
        |key: &str| -> Option<Value> { serde_json::from_str(&config.get_json(key).ok()?).ok() };
    let mode = read("mode")
        .and_then(|m| m.as_str().map(str::to_string))
        .unwrap_or_else(|| "peer".to_string());
    let mut out = Vec::new();
    for key in ["listen/endpoints", "connect/endpoints"] {
        let list = match read(key) {
            Some(Value::Object(mut by_mode)) => by_mode.remove(&mode),
            other => other,
        };
        if let Some(Value::Array(items)) = list {
            out.extend(items.iter().filter_map(|v| v.as_str().map(str::to_string)));
        }
    }
    out
}

static INSECURE_WARNING: Once = Once::new();

/// Decides the links' security for a session on `endpoints` as identity `name`.
pub fn resolve(
    insecure: bool,
    pki_dir: Option<&Path>,
    robot: &str,
    name: &str,
    endpoints: &[String],
) -> Result<LinkSecurity, SessionError> {
    let all_local = endpoints.iter().all(|e| is_loopback(e));
    if insecure {
        if let Some(remote) = endpoints.iter().find(|e| !is_loopback(e)) {
            return Err(SessionError::InsecureOffLoopback(remote.clone()));
        }
        INSECURE_WARNING.call_once(|| {
            eprintln!(
                "WARNING: --insecure: plain TCP, no authentication; any process on this machine can \
                 command the robot"
            )
        });
        return Ok(LinkSecurity::Plain);
    }
    let pki = match pki_dir {
        Some(dir) => Pki::open(dir)?,
        None => {
            let dir = default_pki_dir()?;
            match Pki::open(&dir) {
                Ok(pki) => pki,
                Err(_) if all_local => Pki::provision_local(&dir, robot)?,
                Err(_) => return Err(SessionError::NoPki(dir)),
            }
        }
    };
    Ok(LinkSecurity::Tls {
        identity: pki.identity(name)?,
        pki,
    })
}

/// Every `tcp/` endpoint in a `listen/endpoints` or `connect/endpoints` value (a list, or a map of lists
/// by mode) as `tls/` on the same address; others unchanged.
pub fn upgrade(value: serde_json::Value) -> serde_json::Value {
    use serde_json::Value;
    match value {
        Value::String(s) => match s.strip_prefix("tcp/") {
            Some(address) => Value::String(format!("tls/{address}")),
            None => Value::String(s),
        },
        Value::Array(items) => Value::Array(items.into_iter().map(upgrade).collect()),
        Value::Object(map) => {
            Value::Object(map.into_iter().map(|(k, v)| (k, upgrade(v))).collect())
        }
        other => other,
    }
}

/// The `transport/link/tls` settings for mutual TLS as `identity` (key, JSON value).
pub fn tls_settings(identity: &Identity) -> Vec<(&'static str, String)> {
    let path = |p: &Path| serde_json::to_string(&p.display().to_string()).expect("a string");
    vec![
        (
            "transport/link/tls/root_ca_certificate",
            path(&identity.ca_certificate),
        ),
        (
            "transport/link/tls/listen_certificate",
            path(&identity.certificate),
        ),
        (
            "transport/link/tls/listen_private_key",
            path(&identity.private_key),
        ),
        (
            "transport/link/tls/connect_certificate",
            path(&identity.certificate),
        ),
        (
            "transport/link/tls/connect_private_key",
            path(&identity.private_key),
        ),
        // Both ends show a certificate of the robot's CA.
        ("transport/link/tls/enable_mtls", "true".to_string()),
        // Nodes are known by their certificate's common name, not by a host name.
        (
            "transport/link/tls/verify_name_on_connect",
            "false".to_string(),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_endpoints_are_told_from_remote_ones() {
        for local in [
            "tcp/127.0.0.1:7447",
            "tls/127.0.0.5:1",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(is_loopback(local), "{local}");
        }
        for remote in [
            "tcp/10.231.0.1:7447",
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/robot.local:7447",
            "127.0.0.1:7447",
        ] {
            assert!(!is_loopback(remote), "{remote}");
        }
    }

    #[test]
    fn insecure_is_refused_off_loopback() {
        let remote = ["tcp/10.0.0.2:7447".to_string()];
        let err = resolve(true, None, "tidybot", "arm", &remote).unwrap_err();
        assert!(matches!(err, SessionError::InsecureOffLoopback(_)), "{err}");
        let local = ["tcp/127.0.0.1:7447".to_string()];
        assert!(matches!(
            resolve(true, None, "tidybot", "arm", &local),
            Ok(LinkSecurity::Plain)
        ));
    }

    #[test]
    fn endpoints_are_read_from_lists_and_per_mode_maps() {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", r#""router""#).unwrap();
        config
            .insert_json5(
                "listen/endpoints",
                r#"{ router: ["tcp/0.0.0.0:7447"], peer: ["tcp/10.0.0.1:1"] }"#,
            )
            .unwrap();
        config
            .insert_json5("connect/endpoints", r#"["tcp/127.0.0.1:1"]"#)
            .unwrap();
        let mut found = endpoints_of(&config);
        found.sort();
        assert_eq!(found, ["tcp/0.0.0.0:7447", "tcp/127.0.0.1:1"]);
        let listen: serde_json::Value =
            serde_json::from_str(&config.get_json("listen/endpoints").unwrap()).unwrap();
        assert_eq!(
            upgrade(listen),
            serde_json::json!({ "router": ["tls/0.0.0.0:7447"], "peer": ["tls/10.0.0.1:1"] })
        );
    }
}
