//! `bus delay-proxy`: a TCP relay that holds every byte for a one-way delay (plus jitter) in each
//! direction, standing in for a slow network link where the kernel has no netem. Put between a node and
//! the router it connects to (`--connect` the node to the proxy, the proxy to the router), it delays what
//! the node sends and what it receives alike. Bytes keep their order: a byte read later is never released
//! earlier, so the jitter stretches gaps rather than reordering a stream.
//!
//! It can also partition the link: while `held` is set nothing crosses (in either direction) and bytes pile
//! up, to be delivered in order once it clears, as TCP delivers its backlog when a partition heals. The
//! fault-injection tests use that to show no command held up by a partition moves the robot afterwards.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use rand::{Rng, SeedableRng};

#[derive(Args, Debug, Clone)]
pub struct DelayProxyArgs {
    /// Where the proxy accepts connections (e.g. 127.0.0.1:7450).
    #[arg(long)]
    pub listen: SocketAddr,
    /// The upstream each accepted connection is relayed to (e.g. the router's 10.231.0.1:7447).
    #[arg(long)]
    pub upstream: SocketAddr,
    /// One-way delay in each direction (ms).
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
    /// Extra one-way delay, uniform in [0, jitter] per read (ms).
    #[arg(long, default_value_t = 0.0)]
    pub jitter_ms: f64,
    /// Seed of the jitter.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this long (s; 0: run until killed).
    #[arg(long, default_value_t = 0.0)]
    pub max_seconds: f64,
}

/// The delay of one direction of one connection.
#[derive(Clone)]
struct Link {
    delay: Duration,
    jitter_s: f64,
    seed: u64,
    held: Arc<AtomicBool>,
}

impl Link {
    /// Copies `from` to `to`, each read released `delay + U(0, jitter)` after it arrived, in order.
    fn relay(self, mut from: TcpStream, mut to: TcpStream) {
        let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
        let held = self.held.clone();
        let writer = std::thread::spawn(move || {
            for (due, bytes) in rx {
                std::thread::sleep(due.saturating_duration_since(Instant::now()));
                while held.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(2));
                }
                if to.write_all(&bytes).is_err() {
                    break;
                }
            }
            let _ = to.shutdown(Shutdown::Write);
        });
        let mut rng = rand::rngs::StdRng::seed_from_u64(self.seed);
        let mut last_due = Instant::now();
        let mut buf = vec![0u8; 64 * 1024];
        loop {
            let n = match from.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            let jitter = if self.jitter_s > 0.0 {
                rng.random_range(0.0..self.jitter_s)
            } else {
                0.0
            };
            let due = (Instant::now() + self.delay + Duration::from_secs_f64(jitter)).max(last_due);
            last_due = due;
            if tx.send((due, buf[..n].to_vec())).is_err() {
                break;
            }
        }
        drop(tx);
        let _ = writer.join();
    }
}

/// Accepts and relays until `stop` (or `max_seconds`).
pub fn run(args: &DelayProxyArgs, stop: &AtomicBool) -> Result<()> {
    run_partitionable(args, stop, Arc::new(AtomicBool::new(false)))
}

/// As [`run`], holding every byte back while `held` is set (a partition) and releasing them in order after.
pub fn run_partitionable(
    args: &DelayProxyArgs,
    stop: &AtomicBool,
    held: Arc<AtomicBool>,
) -> Result<()> {
    let listener =
        TcpListener::bind(args.listen).with_context(|| format!("listening on {}", args.listen))?;
    listener.set_nonblocking(true)?;
    eprintln!(
        "delay proxy {} -> {}: {} ms + up to {} ms each way",
        args.listen, args.upstream, args.delay_ms, args.jitter_ms
    );
    let started = Instant::now();
    let mut connections = 0u64;
    while !stop.load(Ordering::Relaxed)
        && (args.max_seconds <= 0.0 || started.elapsed().as_secs_f64() < args.max_seconds)
    {
        let (client, peer) = match listener.accept() {
            Ok(accepted) => accepted,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
            Err(e) => return Err(e).context("accepting a connection"),
        };
        client.set_nonblocking(false)?;
        let upstream = match TcpStream::connect_timeout(&args.upstream, Duration::from_secs(5)) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("{peer}: upstream {} unreachable: {e}", args.upstream);
                continue;
            }
        };
        for s in [&client, &upstream] {
            s.set_nodelay(true)?;
        }
        let link = |direction: u64| Link {
            delay: Duration::from_secs_f64(args.delay_ms.max(0.0) / 1e3),
            jitter_s: args.jitter_ms.max(0.0) / 1e3,
            seed: args.seed ^ (connections << 1 | direction),
            held: held.clone(),
        };
        let (c2, u2) = (client.try_clone()?, upstream.try_clone()?);
        let (up, down) = (link(0), link(1));
        std::thread::spawn(move || up.relay(client, upstream));
        std::thread::spawn(move || down.relay(u2, c2));
        connections += 1;
    }
    Ok(())
}

/// Runs until SIGTERM/SIGINT.
pub fn serve(args: &DelayProxyArgs) -> Result<()> {
    let stop: Arc<AtomicBool> = crate::shutdown::on_terminate()?;
    run(args, &stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_cross_in_order_and_no_sooner_than_the_delay_each_way() {
        let echo = TcpListener::bind("127.0.0.1:0").unwrap();
        let upstream = echo.local_addr().unwrap();
        std::thread::spawn(move || {
            let (mut s, _) = echo.accept().unwrap();
            let mut buf = [0u8; 256];
            while let Ok(n) = s.read(&mut buf) {
                if n == 0 || s.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        });
        let free = TcpListener::bind("127.0.0.1:0").unwrap();
        let listen = free.local_addr().unwrap();
        drop(free);
        let args = DelayProxyArgs {
            listen,
            upstream,
            delay_ms: 40.0,
            jitter_ms: 10.0,
            seed: 1,
            max_seconds: 20.0,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let proxy = std::thread::spawn(move || run(&args, &flag));
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut s = loop {
            match TcpStream::connect(listen) {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(10))
                }
                Err(e) => panic!("proxy not up: {e}"),
            }
        };
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let sent = Instant::now();
        let message: Vec<u8> = (0..200u8).collect();
        for part in message.chunks(50) {
            s.write_all(part).unwrap();
        }
        let mut back = vec![0u8; message.len()];
        s.read_exact(&mut back).unwrap();
        let round_trip = sent.elapsed();
        assert_eq!(back, message, "bytes out of order or changed");
        assert!(round_trip >= Duration::from_millis(80), "{round_trip:?}");
        assert!(round_trip < Duration::from_millis(1000), "{round_trip:?}");
        stop.store(true, Ordering::Relaxed);
        proxy.join().unwrap().unwrap();
    }
}
