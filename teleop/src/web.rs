//! `teleop web`: the phone page and its WebSocket (axum), over HTTPS, for whoever holds the pairing token
//! (`web_security`). The page streams the phone's pose (WebXR), the
//! clutch thumb, the mode and the gripper slider; this side turns them into base and arm targets
//! (`clutch`), publishes them as the `teleop` controller, and runs the episode buttons through the episode
//! state machine. Messages older than `MAX_AGE_MS` on the server's clock (the page estimates the offset from
//! its pings) are dropped and counted; malformed ones are counted and answered with an error, never a panic.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, Result};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, Uri};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use bus::Node;
use serde::Deserialize;

use crate::clutch::{DevicePose, Mode};
pub use crate::station::{EpisodeAction, StationStatus, CONTROLLER};
use crate::station::{Sample, Station};
use crate::web_security::{same_origin, PageCertificate, PairingToken, TlsListener};

/// Teleop samples older than this are dropped (docs/spec/stack.md: 2.5 policy periods).
pub const MAX_AGE_MS: f64 = 250.0;

const PAGE: &str = include_str!("../web/index.html");

/// What the page sends.
#[derive(Debug, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum ClientMessage {
    /// Round-trip and clock-offset probe.
    Ping { client_ms: f64 },
    /// One phone sample. `sent_ms`: when it was taken, on the server's clock as the page estimates it.
    Teleop {
        sent_ms: f64,
        mode: Mode,
        clutch: bool,
        position: [f64; 3],
        orientation: [f64; 4],
        gripper: f64,
    },
    /// Start / End / Reset.
    Episode { action: EpisodeAction },
    /// The STOP button (engage) and its reset.
    Estop { engage: bool },
}

/// What answers the page's WebSocket: the station and the clock the page's samples are stamped on. Every
/// text frame goes through [`Web::handle`] (public so the fuzz target in `fuzz/` drives exactly this).
pub struct Web {
    station: Station,
    start: Instant,
}

impl Web {
    pub fn new(station: Station) -> Self {
        Self {
            station,
            start: Instant::now(),
        }
    }

    /// The clock the page stamps its samples on (ms since the server started).
    pub fn now_ms(&self) -> f64 {
        self.start.elapsed().as_secs_f64() * 1e3
    }

    /// The reply to one text frame; anything malformed is counted and answered with an error.
    pub fn handle(&mut self, text: &str) -> serde_json::Value {
        let message: ClientMessage = match serde_json::from_str(text) {
            Ok(m) => m,
            Err(e) => {
                self.station.status.malformed += 1;
                return serde_json::json!({"type": "error", "error": format!("malformed message: {e}")});
            }
        };
        match message {
            ClientMessage::Ping { client_ms } => {
                serde_json::json!({"type": "pong", "client_ms": client_ms, "server_ms": self.now_ms()})
            }
            ClientMessage::Episode { action } => {
                let result = self.station.episode(action);
                serde_json::json!({"type": "status", "status": self.station.status(), "error": result.err()})
            }
            ClientMessage::Estop { engage } => {
                let result = self.station.estop(engage, "the phone page's STOP button");
                let error = result.err().map(|e| e.to_string());
                serde_json::json!({"type": "status", "status": self.station.status(), "error": error})
            }
            ClientMessage::Teleop {
                sent_ms,
                mode,
                clutch,
                position,
                orientation,
                gripper,
            } => {
                self.station.status.received += 1;
                let age = self.now_ms() - sent_ms;
                if !(age.is_finite() && (-MAX_AGE_MS..=MAX_AGE_MS).contains(&age)) {
                    self.station.status.stale += 1;
                    return serde_json::json!({"type": "dropped", "age_ms": age});
                }
                let sample = Sample {
                    mode,
                    clutch,
                    device: DevicePose {
                        position,
                        orientation,
                    },
                    gripper,
                };
                if let Err(e) = self.station.sample(sample) {
                    self.station.status.last_error = Some(e.to_string());
                }
                serde_json::json!({"type": "ack"})
            }
        }
    }
}

type Shared = Arc<Mutex<Web>>;

/// What every handler reads: the station, and the token a request must carry.
#[derive(Clone)]
struct App {
    station: Shared,
    token: PairingToken,
}

impl App {
    /// Whether `uri` carries the pairing token (`?token=...`).
    fn paired(&self, uri: &Uri) -> bool {
        uri.query()
            .unwrap_or_default()
            .split('&')
            .filter_map(|pair| pair.strip_prefix("token="))
            .any(|given| self.token.matches(given))
    }
}

fn refused(why: &'static str) -> Response {
    (StatusCode::FORBIDDEN, why).into_response()
}

const NO_TOKEN: &str =
    "open the address `teleop web` printed at start: it carries the pairing token";

fn lock(station: &Shared) -> std::sync::MutexGuard<'_, Web> {
    // A panic mid-message cannot leave the station half-updated in a way that matters more than stopping.
    station.lock().unwrap_or_else(|p| p.into_inner())
}

async fn page(State(app): State<App>, uri: Uri) -> Response {
    if !app.paired(&uri) {
        return refused(NO_TOKEN);
    }
    Html(PAGE).into_response()
}

async fn status(State(app): State<App>, uri: Uri) -> Response {
    if !app.paired(&uri) {
        return refused(NO_TOKEN);
    }
    let station = app.station.clone();
    let s = tokio::task::spawn_blocking(move || lock(&station).station.status())
        .await
        .unwrap_or_default();
    Json(s).into_response()
}

async fn websocket(
    ws: WebSocketUpgrade,
    State(app): State<App>,
    uri: Uri,
    headers: HeaderMap,
) -> Response {
    let refusal = if !app.paired(&uri) {
        Some(NO_TOKEN)
    } else if !same_origin(&headers) {
        Some("this page's socket opens only from the page itself (Origin check)")
    } else {
        None
    };
    if let Some(why) = refusal {
        lock(&app.station).station.status.refused += 1;
        return refused(why);
    }
    let station = app.station.clone();
    ws.on_upgrade(move |socket| session(socket, station))
}

async fn session(mut socket: WebSocket, station: Shared) {
    while let Some(Ok(message)) = socket.recv().await {
        let text = match message {
            Message::Text(t) => t.as_str().to_string(),
            Message::Close(_) => break,
            _ => continue,
        };
        let st = station.clone();
        // The bus calls block; keep them off the async workers.
        let reply = tokio::task::spawn_blocking(move || lock(&st).handle(&text)).await;
        let Ok(reply) = reply else { break };
        if socket
            .send(Message::Text(reply.to_string().into()))
            .await
            .is_err()
        {
            break;
        }
    }
}

/// How the page is served: over TLS with `certificate`, to whoever shows `token`.
pub struct PageSecurity {
    pub certificate: PageCertificate,
    pub token: PairingToken,
}

/// The page server on its own runtime thread; it stops when this is dropped.
pub struct WebTeleop {
    address: SocketAddr,
    token: PairingToken,
    station: Shared,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl WebTeleop {
    /// Serves on `listen` (port 0: any free one) as node `node`, episodes of `task` from scene `first_seed`.
    pub fn spawn(
        listen: SocketAddr,
        security: PageSecurity,
        node: Node,
        task: &str,
        first_seed: u64,
    ) -> Result<Self> {
        let station: Shared = Arc::new(Mutex::new(Web::new(Station::new(node, task, first_seed)?)));
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .context("starting the web server's runtime")?;
        let listener = runtime
            .block_on(tokio::net::TcpListener::bind(listen))
            .with_context(|| format!("listening on {listen}"))?;
        let listener = {
            let _inside = runtime.enter();
            TlsListener::new(listener, &security.certificate)?
        };
        let address = axum::serve::Listener::local_addr(&listener)?;
        let token = security.token;
        let app = Router::new()
            .route("/", get(page))
            .route("/status", get(status))
            .route("/ws", get(websocket))
            .with_state(App {
                station: station.clone(),
                token: token.clone(),
            });
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let holder = station.clone();
        let thread = std::thread::spawn(move || {
            runtime.block_on(async move {
                // The station holds the e-stop's latch: it answers who asks whether a page is open or not.
                tokio::spawn(async move {
                    let mut tick = tokio::time::interval(std::time::Duration::from_millis(50));
                    loop {
                        tick.tick().await;
                        let holder = holder.clone();
                        let _ =
                            tokio::task::spawn_blocking(move || lock(&holder).station.poll_estop())
                                .await;
                    }
                });
                let served = axum::serve(listener, app)
                    .with_graceful_shutdown(async {
                        let _ = rx.await;
                    })
                    .await;
                if let Err(e) = served {
                    tracing::warn!("web server stopped: {e}");
                }
            });
        });
        Ok(Self {
            address,
            token,
            station,
            shutdown: Some(tx),
            thread: Some(thread),
        })
    }

    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The page's address with its pairing token: what the operator opens on the phone.
    pub fn url(&self) -> String {
        format!("https://{}/?token={}", self.address, self.token.as_str())
    }

    pub fn status(&self) -> StationStatus {
        lock(&self.station).station.status()
    }

    /// Serves until the thread ends (never, short of an error).
    pub fn wait(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for WebTeleop {
    fn drop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
