//! What makes the phone page safe to serve on a phone's network: HTTPS (rustls; by default a certificate
//! signed by the robot's CA, which also gives WebXR the secure context it needs on a phone), a one-time
//! pairing token printed at start (the Jupyter way) that every request must carry, and an Origin check on the
//! WebSocket, so a web page from elsewhere open in the operator's browser cannot drive the robot
//! (cross-site WebSocket hijacking).

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use axum::http::HeaderMap;
use rand::RngCore;
use tokio::net::{TcpListener, TcpStream};
use tokio_rustls::server::TlsStream;
use tokio_rustls::TlsAcceptor;

/// How long a client may take over its TLS handshake before it is dropped.
const HANDSHAKE_LIMIT: Duration = Duration::from_secs(10);

/// The secret a phone shows to be let in: 128 random bits, in the page's URL.
#[derive(Clone)]
pub struct PairingToken(String);

impl PairingToken {
    pub fn generate() -> Self {
        let mut bytes = [0u8; 16];
        rand::rng().fill_bytes(&mut bytes);
        Self(bytes.iter().map(|b| format!("{b:02x}")).collect())
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether `given` is the token, compared in constant time (no timing hint of how much matched).
    pub fn matches(&self, given: &str) -> bool {
        let (a, b) = (self.0.as_bytes(), given.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }
}

/// Whether a WebSocket upgrade comes from this page: its `Origin` is `https://<Host>`. Browsers always send
/// `Origin` on a WebSocket; a page served from anywhere else names its own.
pub fn same_origin(headers: &HeaderMap) -> bool {
    let header = |name| headers.get(name).and_then(|v| v.to_str().ok());
    match (header("origin"), header("host")) {
        (Some(origin), Some(host)) => origin == format!("https://{host}"),
        _ => false,
    }
}

/// A certificate and key (PEM) for the page.
pub struct PageCertificate {
    pub certificate: String,
    pub key: String,
    /// Where it comes from, for the start-up message.
    pub origin: String,
}

impl PageCertificate {
    /// From files the user gives (`--tls-cert`, `--tls-key`).
    pub fn from_files(certificate: &Path, key: &Path) -> Result<Self> {
        let read =
            |p: &Path| std::fs::read_to_string(p).with_context(|| format!("{}", p.display()));
        Ok(Self {
            certificate: read(certificate)?,
            key: read(key)?,
            origin: format!("{}", certificate.display()),
        })
    }

    /// Signed by the robot's CA in `pki` for `hosts` where this machine holds the CA key, else self-signed
    /// (the phone then asks once whether to trust it).
    pub fn for_hosts(pki: Option<&Path>, hosts: &[String]) -> Result<Self> {
        if let Some(dir) = pki {
            match bus::pki::Pki::open(dir).and_then(|p| p.server_certificate(hosts)) {
                Ok((certificate, key)) => {
                    return Ok(Self {
                        certificate,
                        key,
                        origin: format!("signed by the robot's CA in {}", dir.display()),
                    })
                }
                Err(e) => tracing::info!("page certificate not from the robot's CA: {e}"),
            }
        }
        let key = rcgen::KeyPair::generate()?;
        let certificate = rcgen::CertificateParams::new(hosts.to_vec())?.self_signed(&key)?;
        Ok(Self {
            certificate: certificate.pem(),
            key: key.serialize_pem(),
            origin: "self-signed".to_string(),
        })
    }

    fn server_config(&self) -> Result<rustls::ServerConfig> {
        use rustls::pki_types::pem::PemObject;
        use rustls::pki_types::{CertificateDer, PrivateKeyDer};
        let chain = CertificateDer::pem_slice_iter(self.certificate.as_bytes())
            .collect::<Result<Vec<_>, _>>()
            .context("the page certificate")?;
        let key = PrivateKeyDer::from_pem_slice(self.key.as_bytes()).context("the page key")?;
        // ring, as zenoh's TLS link uses it (rustls deprecates it only for its lack of post-quantum key
        // exchange; aws-lc-rs would add a C build of minutes).
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        Ok(rustls::ServerConfig::builder_with_provider(provider)
            .with_safe_default_protocol_versions()?
            .with_no_client_auth()
            .with_single_cert(chain, key)?)
    }
}

/// The names a certificate for a page on `address` must hold: the address itself, and loopback's names when
/// it listens on every interface or on loopback.
pub fn hosts_for(address: SocketAddr, extra: &[String]) -> Vec<String> {
    let mut hosts: Vec<String> = extra.to_vec();
    let ip = address.ip();
    if ip.is_unspecified() || ip.is_loopback() {
        hosts.extend(["localhost".to_string(), "127.0.0.1".to_string()]);
    }
    if !ip.is_unspecified() {
        hosts.push(ip.to_string());
    }
    hosts.dedup();
    hosts
}

/// A TCP listener whose connections come out TLS: each handshake runs on its own task (with a time limit),
/// so a client that connects and says nothing holds up no one else.
pub struct TlsListener {
    address: SocketAddr,
    accepted: tokio::sync::mpsc::Receiver<(TlsStream<TcpStream>, SocketAddr)>,
}

impl TlsListener {
    /// Must be called inside the runtime that will serve.
    pub fn new(listener: TcpListener, certificate: &PageCertificate) -> Result<Self> {
        let address = listener.local_addr()?;
        let acceptor = TlsAcceptor::from(Arc::new(certificate.server_config()?));
        let (tx, accepted) = tokio::sync::mpsc::channel(16);
        tokio::spawn(async move {
            loop {
                let (tcp, peer) = match listener.accept().await {
                    Ok(c) => c,
                    Err(e) => {
                        tracing::warn!("page listener: {e}");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                        continue;
                    }
                };
                let (acceptor, tx) = (acceptor.clone(), tx.clone());
                tokio::spawn(async move {
                    match tokio::time::timeout(HANDSHAKE_LIMIT, acceptor.accept(tcp)).await {
                        Ok(Ok(tls)) => {
                            let _ = tx.send((tls, peer)).await;
                        }
                        Ok(Err(e)) => tracing::info!("TLS handshake with {peer} failed: {e}"),
                        Err(_) => tracing::info!("TLS handshake with {peer} timed out"),
                    }
                });
            }
        });
        Ok(Self { address, accepted })
    }
}

impl axum::serve::Listener for TlsListener {
    type Io = TlsStream<TcpStream>;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        match self.accepted.recv().await {
            Some(connection) => connection,
            // The accept task ends only with the runtime.
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok(self.address)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_token_matches_only_itself() {
        let token = PairingToken::generate();
        assert_eq!(token.as_str().len(), 32);
        assert!(token.matches(token.as_str()));
        assert!(!token.matches(""));
        assert!(!token.matches(&token.as_str()[..31]));
        assert!(!PairingToken::generate().matches(token.as_str()));
    }

    #[test]
    fn only_the_page_s_own_origin_may_open_the_socket() {
        let headers = |origin: Option<&str>| {
            let mut h = HeaderMap::new();
            h.insert("host", "192.168.1.5:8443".parse().unwrap());
            if let Some(o) = origin {
                h.insert("origin", o.parse().unwrap());
            }
            h
        };
        assert!(same_origin(&headers(Some("https://192.168.1.5:8443"))));
        assert!(!same_origin(&headers(Some("https://evil.example"))));
        assert!(!same_origin(&headers(Some("http://192.168.1.5:8443"))));
        assert!(!same_origin(&headers(None)));
    }
}
