//! A session's processes, started from its plan (the router first, the clients once it accepts
//! connections) and stopped together: when this is dropped, and when this process dies (`child`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use bus::liveliness::AliveWatch;
use bus::{Node, SessionConfig};

use super::child::ChildProcess;
use super::plan::{NodeSpec, SessionPlan};
use super::START_LIMIT;

/// One node's process and how often it has been started.
struct Started {
    child: ChildProcess,
    starts: usize,
}

/// The running processes of one plan, each stopped when this is dropped.
pub struct Running {
    plan: SessionPlan,
    logs: PathBuf,
    /// The process of each of the plan's nodes, in the plan's order.
    nodes: Vec<Started>,
}

impl Running {
    /// Starts every node of `plan`, each logging to `logs/<name>.log`; the plan itself goes to
    /// `logs/session.json`, so what ran is on record beside what it wrote.
    pub fn launch(plan: SessionPlan, logs: &Path) -> Result<Self> {
        plan.validate()?;
        std::fs::create_dir_all(logs).with_context(|| format!("creating {}", logs.display()))?;
        let record = logs.join("session.json");
        std::fs::write(&record, serde_json::to_string_pretty(&plan)?)
            .with_context(|| format!("writing {}", record.display()))?;
        let mut nodes = Vec::with_capacity(plan.nodes.len());
        for spec in &plan.nodes {
            let log = logs.join(format!("{}.log", spec.name));
            let mut child = spawn(spec, &log)?;
            if spec.router {
                // Clients cannot open a session before their router listens.
                wait_for_listener(plan.port, &mut child, &spec.name, &log, START_LIMIT)?;
            }
            nodes.push(Started { child, starts: 1 });
        }
        Ok(Self {
            plan,
            logs: logs.to_path_buf(),
            nodes,
        })
    }

    /// The router's endpoint.
    pub fn hub(&self) -> String {
        bus::session::loopback_endpoint(self.plan.port)
    }

    pub fn logs(&self) -> &Path {
        &self.logs
    }

    /// An error naming the first process that has exited (they all run for the whole session).
    pub fn check(&mut self) -> Result<()> {
        self.check_all_but(&[])
    }

    /// As [`Running::check`], except for the processes named in `tolerated` (whose loss the caller handles).
    pub fn check_all_but(&mut self, tolerated: &[&str]) -> Result<()> {
        match self.exited_all_but(tolerated) {
            Some((name, status)) => bail!(
                "{name} exited ({status}); its log is in {}",
                self.logs.display()
            ),
            None => Ok(()),
        }
    }

    /// `result`, unless it failed and one of the processes not in `tolerated` has exited meanwhile: then
    /// that (a query to a process that died fails for want of an answer, which is not the reason).
    pub fn unless_one_exited<T>(&mut self, tolerated: &[&str], result: Result<T>) -> Result<T> {
        if result.is_err() {
            self.check_all_but(tolerated)?;
        }
        result
    }

    /// The first process that has exited, with how it ended.
    pub fn exited(&mut self) -> Option<(String, std::process::ExitStatus)> {
        self.exited_all_but(&[])
    }

    fn exited_all_but(&mut self, tolerated: &[&str]) -> Option<(String, std::process::ExitStatus)> {
        self.plan
            .nodes
            .iter()
            .zip(&mut self.nodes)
            .filter(|(spec, _)| !tolerated.contains(&spec.name.as_str()))
            .find_map(|(spec, n)| n.child.exited().map(|s| (spec.name.clone(), s)))
    }

    /// The nodes of the plan that announce themselves but are not alive on `alive`.
    pub fn missing(&self, alive: &AliveWatch) -> Vec<String> {
        self.plan
            .announced()
            .into_iter()
            .filter(|n| !alive.is_alive(n))
            .map(String::from)
            .collect()
    }

    /// Waits until every node that announces itself is alive on `alive` (an error naming those that are
    /// not after `limit`, or the first process that exits meanwhile).
    /// Opens node `name` on `session` once the session's router accepts it. A process of the session that
    /// exits meanwhile (a router that failed at start) is an error at once, naming its log, rather than a
    /// wait of `limit` for a router that will never come.
    pub fn join_when_up(
        &mut self,
        name: &str,
        session: &SessionConfig,
        limit: Duration,
    ) -> Result<Node> {
        let deadline = Instant::now() + limit;
        // Short tries, so that a process that exits meanwhile is seen at once.
        let session = SessionConfig {
            connect_timeout_ms: 500,
            ..session.clone()
        };
        loop {
            self.check()?;
            match Node::open(name, &session) {
                Ok(node) => return Ok(node),
                Err(err) if Instant::now() > deadline => {
                    return Err(err)
                        .with_context(|| format!("joining the session's router within {limit:?}"))
                }
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    }

    pub fn wait_until_up(&mut self, alive: &AliveWatch, limit: Duration) -> Result<()> {
        let deadline = Instant::now() + limit;
        loop {
            self.check()?;
            let missing = self.missing(alive);
            if missing.is_empty() {
                return Ok(());
            }
            if Instant::now() > deadline {
                bail!(
                    "{missing:?} did not come up within {limit:?} (logs in {})",
                    self.logs.display()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Starts node `name` again (after it died), logging to `logs/<name>.<k>.log` for its k-th restart.
    pub fn restart(&mut self, name: &str) -> Result<()> {
        let i = self
            .plan
            .nodes
            .iter()
            .position(|n| n.name == name)
            .with_context(|| format!("the session has no node {name}"))?;
        let node = &mut self.nodes[i];
        let log = self.logs.join(format!("{name}.{}.log", node.starts));
        node.child = spawn(&self.plan.nodes[i], &log)?;
        node.starts += 1;
        Ok(())
    }
}

impl Drop for Running {
    /// Asks every process to stop, gives them a moment to do so cleanly, then kills what is left
    /// (`ChildProcess`'s drop): clients first go down with their router still there.
    fn drop(&mut self) {
        for node in self.nodes.iter_mut().rev() {
            node.child.terminate();
        }
        let deadline = Instant::now() + STOP_GRACE;
        while Instant::now() < deadline && self.nodes.iter_mut().any(|n| n.child.exited().is_none())
        {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// How long the processes of a stopping session get to exit after SIGTERM.
const STOP_GRACE: Duration = Duration::from_secs(3);

fn spawn(spec: &NodeSpec, log: &Path) -> Result<ChildProcess> {
    ChildProcess::spawn(spec.netns.as_deref(), &spec.binary, &spec.args, log)
        .with_context(|| format!("starting node {}", spec.name))
}

/// Waits until something accepts TCP connections on loopback `port`, or the router `name` that should has
/// exited.
fn wait_for_listener(
    port: u16,
    router: &mut ChildProcess,
    name: &str,
    log: &Path,
    limit: Duration,
) -> Result<()> {
    let deadline = Instant::now() + limit;
    let address = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    while std::net::TcpStream::connect_timeout(&address, Duration::from_millis(200)).is_err() {
        // A router that failed at start (a bad flag, a port taken) is said at once, not waited for.
        if let Some(status) = router.exited() {
            bail!(
                "{name} exited ({status}) before listening on port {port}; its log is {}",
                log.display()
            );
        }
        if Instant::now() > deadline {
            bail!("the router did not listen on port {port} within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}
