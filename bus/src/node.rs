//! A node: one process's place on the bus (its session, name, key builder and clock), and the factory of its
//! publishers, subscribers and liveliness.

use std::sync::Arc;

use crate::clock::{Clock, WallClock};
use crate::error::BusError;
use crate::keys::Keys;
use crate::liveliness::{AliveToken, AliveWatch};
use crate::msg::Message;
use crate::pubsub::{Delivery, Publisher, Qos, Subscriber};
use crate::ros2::presence::GraphNode;
use crate::router_report::{ReportTo, RouterReport};
use crate::service::Service;
use crate::session::{SessionConfig, SessionError};

pub struct Node {
    name: String,
    session: zenoh::Session,
    keys: Keys,
    clock: Arc<dyn Clock>,
    /// A router's report on `<robot>/status/<name>`: what its access control refused, and who is connected
    /// where asked for.
    report: Option<RouterReport>,
    /// Whether (and how often at least) the router's report lists the connected sessions.
    connected_every: Option<std::time::Duration>,
    /// In ROS 2 mode (`--ros2`): the node in ROS 2's graph, through which its topics are declared.
    graph: Option<GraphNode>,
}

impl Node {
    /// Opens a session as described by `config`, stamping with the wall clock.
    pub fn open(name: &str, config: &SessionConfig) -> Result<Self, BusError> {
        let keys = config.keys()?;
        // The name becomes a key element (`<robot>/alive/<name>`), so it obeys the same rules.
        keys.alive(name)?;
        let (session, enforcing) = config.open_enforcing(Some(name))?;
        let graph = match config.ros2() {
            Some(ros2) => {
                for element in [keys.robot(), name] {
                    if !crate::ros2::names::is_ros_name_element(element) {
                        return Err(SessionError::NotRosName(element.to_string()).into());
                    }
                }
                Some(GraphNode::declare(&session, ros2, keys.robot(), name)?)
            }
            None => None,
        };
        let mut node = Self {
            name: name.to_string(),
            session,
            keys,
            clock: Arc::new(WallClock),
            report: None,
            connected_every: None,
            graph,
        };
        if enforcing {
            node.start_report()?;
        }
        Ok(node)
    }

    /// (Re)starts the router's report on `<robot>/status/<name>`: its refusals, and the connected sessions
    /// if asked for.
    fn start_report(&mut self) -> Result<(), BusError> {
        // The new report starts before the old one stops: should it fail, the old one goes on.
        let to = ReportTo {
            node: &self.name,
            status_key: &self.keys.status(&self.name)?,
            clock: self.clock.clone(),
            graph: self.graph.as_ref(),
            connected_every: self.connected_every,
        };
        self.report = Some(RouterReport::start(self.session.clone(), to)?);
        Ok(())
    }

    /// For a router: says on its status which identities are connected (`bus::hub`) whenever that
    /// changes and at least `every`, from the same read of its metrics as its refusals.
    pub fn report_connected(mut self, every: std::time::Duration) -> Result<Self, BusError> {
        self.connected_every = Some(every);
        self.start_report()?;
        Ok(self)
    }

    /// As [`Node::open`], retried for up to `limit` while it fails: a client whose router is a process
    /// just started cannot open its session until the router listens (each try waits for it for what is
    /// left of `limit`, rather than the config's connect timeout).
    pub fn open_when_up(
        name: &str,
        config: &SessionConfig,
        limit: std::time::Duration,
    ) -> Result<Self, BusError> {
        let deadline = std::time::Instant::now() + limit;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            let config = SessionConfig {
                connect_timeout_ms: left.as_millis() as u64,
                ..config.clone()
            };
            match Self::open(name, &config) {
                Ok(node) => return Ok(node),
                Err(_) if std::time::Instant::now() < deadline => {
                    std::thread::sleep(std::time::Duration::from_millis(100))
                }
                Err(err) => return Err(err),
            }
        }
    }

    /// Stamps with `clock` instead of the wall clock (a simulated clock).
    pub fn with_clock(mut self, clock: Arc<dyn Clock>) -> Self {
        self.clock = clock;
        // A router's report stamps with the new clock too; where it cannot restart, the old one goes on
        // (stamped with the old clock) rather than nothing.
        if self.report.is_some() {
            if let Err(err) = self.start_report() {
                tracing::warn!("the router's report keeps its old clock: {err}");
            }
        }
        self
    }

    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn keys(&self) -> &Keys {
        &self.keys
    }
    pub fn clock(&self) -> &Arc<dyn Clock> {
        &self.clock
    }
    /// The raw Zenoh session, for queryables and anything the typed layer does not cover.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    pub fn publisher<M: Message>(&self, key: &str, qos: Qos) -> Result<Publisher<M>, BusError> {
        Publisher::declare(
            &self.session,
            key,
            qos,
            self.clock.clone(),
            self.graph.as_ref(),
        )
    }

    pub fn subscriber<M: Message>(
        &self,
        key: &str,
        delivery: Delivery,
    ) -> Result<Subscriber<M>, BusError> {
        Subscriber::declare(&self.session, key, delivery, self.graph.as_ref())
    }

    /// A subscriber whose [`Delivery::NewestPerKey`] inbox keeps the newest samples of each class
    /// `class_of` names (e.g. the e-stop's engages apart from everything else on its key).
    pub fn subscriber_classed<M: Message>(
        &self,
        key: &str,
        delivery: Delivery,
        class_of: fn(&crate::Received<M>) -> &str,
    ) -> Result<Subscriber<M>, BusError> {
        Subscriber::declare_classed(&self.session, key, delivery, class_of, self.graph.as_ref())
    }

    /// Serves requests on `key` (poll it with [`Service::try_next`]).
    pub fn service<Req: Message + Default, Rep: Message>(
        &self,
        key: &str,
    ) -> Result<Service<Req, Rep>, BusError> {
        Service::declare(&self.session, key)
    }

    /// Calls a service, waiting at most `timeout`.
    pub fn call<Req: Message, Rep: Message>(
        &self,
        key: &str,
        request: &Req,
        timeout: std::time::Duration,
    ) -> Result<Rep, BusError> {
        crate::service::call(&self.session, key, request, timeout)
    }

    /// Calls every service on the wildcard `key`, gathering the answers that come within `timeout`.
    pub fn call_all<Req: Message, Rep: Message>(
        &self,
        key: &str,
        request: &Req,
        timeout: std::time::Duration,
    ) -> Result<Vec<crate::service::Answer<Rep>>, BusError> {
        crate::service::call_all(&self.session, key, request, timeout)
    }

    /// Declares `<robot>/alive/<name>` for as long as the token is held.
    pub fn declare_alive(&self) -> Result<AliveToken, BusError> {
        AliveToken::declare(&self.session, &self.keys.alive(&self.name)?)
    }

    /// Watches every node of this robot.
    pub fn watch_alive(&self) -> Result<AliveWatch, BusError> {
        AliveWatch::declare(&self.session, &self.keys.alive_any())
    }
}
