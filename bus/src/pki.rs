//! The robot's public-key infrastructure: one certificate authority per robot and one certificate per node
//! identity, for mutual TLS between every node and the robot's router (zenoh's own `tls` transport; no
//! home-made crypto: keys and certificates come from `rcgen`).
//!
//! Layout of a PKI directory (created 0700; private keys written 0600, never logged):
//! - `ca.pem`, `ca.key`: the robot's CA. Only the machine that issues identities needs `ca.key`.
//! - `identities.json`: every identity issued, with its role (what the router's access control is made
//!   from).
//! - `nodes/<name>/cert.pem`, `nodes/<name>/key.pem`: one identity; its certificate's common name is the
//!   name, so zenoh's access control can match it (`cert_common_names`).
//!
//! A laptop gets its identity by copying `ca.pem` and `nodes/<name>/` from the robot (`stack pki issue NAME
//! --role ROLE --dir D` on the robot), never the CA key.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose,
};
use serde::{Deserialize, Serialize};

const CA_CERT: &str = "ca.pem";
const CA_KEY: &str = "ca.key";
const IDENTITIES: &str = "identities.json";
const NODES: &str = "nodes";
/// How long a node certificate is valid (days); the CA's is ten times as long.
const NODE_VALID_DAYS: i64 = 365;

/// What an identity may do on the bus (`docs/spec/stack.md` section 7).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Episode events, e-stop engage and reset, scene resets.
    Operator,
    /// Base and arm commands (teleop, the policy's executor, replay, the expert).
    Controller,
    /// Hardware state and cameras out, hardware commands in (the simulator, hardware drivers).
    Driver,
    /// Hardware commands, state and status out; commands, events and the e-stop in (base, arm).
    Daemon,
    /// Subscribes only (the recorder, a laptop watching).
    Viewer,
    /// An operator station that also drives (teleop, `replay run --bus`, which runs its own episodes): an
    /// operator's and a controller's rights together.
    Station,
}

/// The identities of the stack's own processes as one machine runs them all (`stack pki init`, and the
/// default PKI a process makes on first use): the robot's processes, the operators of `stack eval` and of a
/// teleop station, the policy server, replay, a viewer (a laptop watching), and the bus tools.
pub const LOCAL_IDENTITIES: [(&str, Role); 19] = [
    // The robot's router on hardware (`bus router`): its own messages pass no access control of its own.
    ("router", Role::Viewer),
    ("sim", Role::Driver),
    // The base's Phoenix 6 driver (`base/phoenix6/`), in the simulator's place on a TidyBot++ base.
    ("base_driver", Role::Driver),
    ("camera_base", Role::Driver),
    ("camera_wrist", Role::Driver),
    ("base", Role::Daemon),
    ("arm", Role::Daemon),
    ("executor", Role::Controller),
    ("recorder", Role::Viewer),
    ("policy", Role::Controller),
    ("eval", Role::Operator),
    ("teleop", Role::Station),
    ("replay", Role::Station),
    ("operator", Role::Operator),
    ("viewer", Role::Viewer),
    ("bus-send", Role::Viewer),
    ("bus-recv", Role::Viewer),
    ("bus-echo", Role::Viewer),
    ("bus-bench", Role::Viewer),
];

#[derive(Debug, thiserror::Error)]
pub enum PkiError {
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{0}")]
    Invalid(String),
    #[error("generating a key or certificate: {0}")]
    Crypto(#[from] rcgen::Error),
}

fn io(path: &Path, e: impl std::fmt::Display) -> PkiError {
    PkiError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The files of one identity, as zenoh's TLS configuration takes them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    pub name: String,
    pub ca_certificate: PathBuf,
    pub certificate: PathBuf,
    pub private_key: PathBuf,
}

/// A PKI directory.
#[derive(Debug, Clone)]
pub struct Pki {
    dir: PathBuf,
}

/// Identity names are file names and certificate common names: letters, digits, `-` and `_`.
fn check_name(name: &str) -> Result<(), PkiError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(PkiError::Invalid(format!(
            "identity `{name}`: use 1 to 64 letters, digits, `-` or `_`"
        )))
    }
}

/// Writes `contents` to `path`, readable by its owner only where `secret`.
fn write_file(path: &Path, contents: &str, secret: bool) -> Result<(), PkiError> {
    use std::os::unix::fs::OpenOptionsExt;
    let tmp = path.with_extension("tmp");
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(if secret { 0o600 } else { 0o644 })
        .open(&tmp)
        .map_err(|e| io(&tmp, e))?;
    file.write_all(contents.as_bytes())
        .and_then(|_| file.sync_all())
        .map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

fn create_dir_private(dir: &Path) -> Result<(), PkiError> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .map_err(|e| io(dir, e))
}

fn validity(params: &mut CertificateParams, days: i64) {
    let now = time::OffsetDateTime::now_utc();
    // A day of slack before now, for clocks a little behind the issuer's.
    params.not_before = now - time::Duration::days(1);
    params.not_after = now + time::Duration::days(days);
}

/// The CA's parameters: the same every time for a robot, so the CA can sign again from its key alone.
fn ca_params(robot: &str) -> Result<CertificateParams, PkiError> {
    let mut params = CertificateParams::new(Vec::<String>::new())?;
    let mut dn = DistinguishedName::new();
    dn.push(DnType::CommonName, format!("{robot} robot CA"));
    dn.push(DnType::OrganizationName, "tidybot-rs");
    params.distinguished_name = dn;
    params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    Ok(params)
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct Registry {
    robot: String,
    identities: BTreeMap<String, Role>,
}

impl Pki {
    /// Makes a new CA for `robot` in `dir` (refused where one exists: its identities would all stop
    /// working).
    pub fn init(dir: &Path, robot: &str) -> Result<Self, PkiError> {
        if dir.join(CA_CERT).exists() {
            return Err(PkiError::Invalid(format!(
                "{} already holds a CA; issue identities from it, or choose another directory",
                dir.display()
            )));
        }
        create_dir_private(dir)?;
        let key = KeyPair::generate()?;
        let mut params = ca_params(robot)?;
        validity(&mut params, 10 * NODE_VALID_DAYS);
        let cert = params.self_signed(&key)?;
        write_file(&dir.join(CA_KEY), &key.serialize_pem(), true)?;
        write_file(&dir.join(CA_CERT), &cert.pem(), false)?;
        let pki = Self {
            dir: dir.to_path_buf(),
        };
        pki.write_registry(&Registry {
            robot: robot.to_string(),
            identities: BTreeMap::new(),
        })?;
        Ok(pki)
    }

    /// An existing PKI directory (a CA certificate at least).
    pub fn open(dir: &Path) -> Result<Self, PkiError> {
        let ca = dir.join(CA_CERT);
        if !ca.is_file() {
            return Err(io(
                &ca,
                "no CA certificate here (`stack pki init` makes one)",
            ));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    /// The PKI in `dir`, or where there is none a new CA with every [`LOCAL_IDENTITIES`] issued, made whole
    /// before it appears: processes started together (`sim serve & base run & arm run`) may all find `dir`
    /// missing, and each must see either nothing or a complete PKI. Each builds one beside `dir` and renames
    /// it into place; the first rename wins and the others use the winner's.
    pub fn provision_local(dir: &Path, robot: &str) -> Result<Self, PkiError> {
        if let Ok(pki) = Self::open(dir) {
            return Ok(pki);
        }
        let parent = dir.parent().unwrap_or(Path::new("."));
        create_dir_private(parent)?;
        static STAGING: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let staging = parent.join(format!(
            ".{}.{}-{}",
            dir.file_name().and_then(|n| n.to_str()).unwrap_or("pki"),
            std::process::id(),
            STAGING.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&staging);
        let built = Self::init(&staging, robot).and_then(|pki| pki.issue_local_identities());
        if let Err(e) = built {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
        match std::fs::rename(&staging, dir) {
            Ok(()) => eprintln!("made {robot}'s PKI for this machine in {}", dir.display()),
            // Another process got there first (or `dir` is in the way): use what is there.
            Err(_) => {
                let _ = std::fs::remove_dir_all(&staging);
            }
        }
        Self::open(dir)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn registry(&self) -> Result<Registry, PkiError> {
        let path = self.dir.join(IDENTITIES);
        let text = std::fs::read_to_string(&path).map_err(|e| io(&path, e))?;
        serde_json::from_str(&text).map_err(|e| io(&path, e))
    }

    fn write_registry(&self, registry: &Registry) -> Result<(), PkiError> {
        let text = serde_json::to_string_pretty(registry).expect("the registry serialises");
        write_file(&self.dir.join(IDENTITIES), &text, false)
    }

    /// Every identity issued here, with its role.
    pub fn identities(&self) -> Result<BTreeMap<String, Role>, PkiError> {
        Ok(self.registry()?.identities)
    }

    /// Issues every one of [`LOCAL_IDENTITIES`] (`stack pki init`, [`Pki::provision_local`]).
    pub fn issue_local_identities(&self) -> Result<(), PkiError> {
        LOCAL_IDENTITIES
            .iter()
            .try_for_each(|(name, role)| self.issue(name, *role).map(drop))
    }

    /// The CA that signs here, from `ca.key`, which only the machine that issues identities holds.
    fn issuer(&self, robot: &str) -> Result<Issuer<'static, KeyPair>, PkiError> {
        let ca_key_path = self.dir.join(CA_KEY);
        let ca_key_pem = std::fs::read_to_string(&ca_key_path).map_err(|e| {
            io(
                &ca_key_path,
                format!("{e} (identities are issued where the CA key is: on the robot)"),
            )
        })?;
        Ok(Issuer::new(
            ca_params(robot)?,
            KeyPair::from_pem(&ca_key_pem)?,
        ))
    }

    /// Issues (or issues again, with a new key) identity `name` with `role`, signed by this CA; needs
    /// `ca.key`. The certificate is good for both ends of a link (server and client authentication) and
    /// names loopback, so a node may listen as well as connect.
    pub fn issue(&self, name: &str, role: Role) -> Result<Identity, PkiError> {
        check_name(name)?;
        let mut registry = self.registry()?;
        let issuer = self.issuer(&registry.robot)?;
        let key = KeyPair::generate()?;
        let mut params =
            CertificateParams::new(vec!["localhost".to_string(), "127.0.0.1".to_string()])?;
        let mut dn = DistinguishedName::new();
        dn.push(DnType::CommonName, name);
        dn.push(
            DnType::OrganizationalUnitName,
            format!("{role:?}").to_lowercase(),
        );
        params.distinguished_name = dn;
        params.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        validity(&mut params, NODE_VALID_DAYS);
        let cert = params.signed_by(&key, &issuer)?;
        let node_dir = self.dir.join(NODES).join(name);
        create_dir_private(&node_dir)?;
        write_file(&node_dir.join("key.pem"), &key.serialize_pem(), true)?;
        write_file(&node_dir.join("cert.pem"), &cert.pem(), false)?;
        registry.identities.insert(name.to_string(), role);
        self.write_registry(&registry)?;
        self.identity(name)
    }

    /// A TLS server certificate and its key (PEM) for `hosts` (DNS names or IP addresses), signed by this
    /// CA, not a bus identity: for a web page the robot serves (`teleop web`), which a phone that trusts the
    /// robot's CA then opens without a warning. Needs `ca.key`; nothing is written.
    pub fn server_certificate(&self, hosts: &[String]) -> Result<(String, String), PkiError> {
        let issuer = self.issuer(&self.registry()?.robot)?;
        let key = KeyPair::generate()?;
        let mut params = CertificateParams::new(hosts.to_vec())?;
        params.distinguished_name.push(
            DnType::CommonName,
            hosts.first().cloned().unwrap_or_default(),
        );
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
        validity(&mut params, NODE_VALID_DAYS);
        let cert = params.signed_by(&key, &issuer)?;
        Ok((cert.pem(), key.serialize_pem()))
    }

    /// The files of identity `name`, which must have been issued (here, or copied here).
    pub fn identity(&self, name: &str) -> Result<Identity, PkiError> {
        check_name(name)?;
        let node_dir = self.dir.join(NODES).join(name);
        let identity = Identity {
            name: name.to_string(),
            ca_certificate: self.dir.join(CA_CERT),
            certificate: node_dir.join("cert.pem"),
            private_key: node_dir.join("key.pem"),
        };
        for path in [&identity.certificate, &identity.private_key] {
            if !path.is_file() {
                return Err(io(
                    path,
                    format!("no identity `{name}` here (`stack pki issue {name} --role ROLE`)"),
                ));
            }
        }
        Ok(identity)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_ca_issues_identities_with_private_keys_only_their_owner_reads() {
        let dir = tempfile::tempdir().unwrap();
        let pki = Pki::init(&dir.path().join("pki"), "tidybot").unwrap();
        assert!(
            Pki::init(pki.dir(), "tidybot").is_err(),
            "a second CA over the first"
        );
        let id = pki.issue("policy", Role::Controller).unwrap();
        for secret in [&id.private_key, &pki.dir().join(CA_KEY)] {
            let mode = std::fs::metadata(secret).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{}", secret.display());
        }
        let pem = std::fs::read_to_string(&id.certificate).unwrap();
        assert!(pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert_eq!(
            pki.identities().unwrap().get("policy"),
            Some(&Role::Controller)
        );
        assert_eq!(pki.identity("policy").unwrap(), id);
        assert!(pki.identity("nobody").is_err());
        assert!(pki.issue("../evil", Role::Operator).is_err());
        // Without the CA key (a laptop that got a copy of its identity), nothing can be issued.
        std::fs::remove_file(pki.dir().join(CA_KEY)).unwrap();
        let err = pki
            .issue("teleop", Role::Controller)
            .unwrap_err()
            .to_string();
        assert!(err.contains("where the CA key is"), "{err}");
    }

    #[test]
    fn processes_provisioning_at_once_all_get_the_same_complete_pki() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("data/tidybot/pki");
        let cas: Vec<String> = std::thread::scope(|s| {
            let workers: Vec<_> = (0..4)
                .map(|_| s.spawn(|| Pki::provision_local(&target, "tidybot").unwrap()))
                .collect();
            workers
                .into_iter()
                .map(|w| {
                    let pki = w.join().unwrap();
                    assert_eq!(pki.identities().unwrap().len(), LOCAL_IDENTITIES.len());
                    std::fs::read_to_string(pki.dir().join(CA_CERT)).unwrap()
                })
                .collect()
        });
        assert!(cas.windows(2).all(|w| w[0] == w[1]), "one CA for all");
        let leftovers = std::fs::read_dir(target.parent().unwrap()).unwrap().count();
        assert_eq!(leftovers, 1, "no staging directory left behind");
    }
}
