//! `bus bench`: round-trip latency between two processes on loopback, printed as a table (performance
//! targets live in benchmarks, not in timed tests). The far end is `bus echo`, this executable again.

use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use bus::msg::sensor_msgs::Image;
use bus::msg::tidybot_msgs::BaseCommand;
use bus::msg::Header;
use bus::session::{free_loopback_port, loopback_endpoint};
use bus::{Delivery, Message, Node, SessionConfig};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use crate::echo::{Probe, BENCH_NODE, ECHO_NODE};
use bus::percentiles::Percentiles;

#[derive(Args)]
pub struct BenchArgs {
    /// Round trips per payload, sent back to back.
    #[arg(long, default_value_t = 2000)]
    samples: usize,
    /// Round trips per payload at the paced rate.
    #[arg(long, default_value_t = 250)]
    paced_samples: usize,
    /// Rate of the paced runs [Hz].
    #[arg(long, default_value_t = 50.0)]
    rate_hz: f64,
    /// Also print the figures as one JSON object on the last line.
    #[arg(long)]
    json: bool,
}

/// The echo as a child process, killed when dropped. It also leaves by itself when the benchmark node's
/// liveliness token goes, so a benchmark killed before it can drop this leaves nothing behind.
struct Echo(std::process::Child);

impl Echo {
    fn start(endpoint: String) -> Result<Self> {
        let exe = std::env::current_exe().context("locating the bus executable")?;
        let child = std::process::Command::new(&exe)
            .args(["echo", "--connect", &endpoint, "--follow", BENCH_NODE])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .spawn()
            .with_context(|| format!("starting the echo ({})", exe.display()))?;
        Ok(Self(child))
    }
}

impl Drop for Echo {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One row of the table.
#[derive(serde::Serialize)]
struct Row {
    payload: &'static str,
    bytes: usize,
    spacing: String,
    lost: usize,
    rtt_us: Percentiles,
}

/// An 84x84 rgb8 image, the size of a policy camera frame.
fn image_probe() -> Image {
    let data: Vec<u8> = (0..84 * 84 * 3).map(|i| (i % 251) as u8).collect();
    Image::rgb8(Header::default(), 84, 84, data)
}

/// A base velocity command, the smallest message a controller sends.
fn command_probe() -> BaseCommand {
    BaseCommand {
        mode: BaseCommand::MODE_VELOCITY,
        source: "bench".into(),
        target: [0.1, 0.0, 0.2],
        ..Default::default()
    }
}

/// Lost pings and round-trip times [us].
struct Measured {
    lost: usize,
    rtts_us: Vec<f64>,
    bytes: usize,
}

/// Measures `n` round trips of `M`, `spacing` apart (zero: back to back). A ping is matched to its pong by
/// the header stamp, which the echo leaves untouched.
fn round_trips<M: Message + Clone>(
    node: &Node,
    probe: Probe,
    template: M,
    n: usize,
    spacing: Duration,
    bar: &ProgressBar,
) -> Result<Measured> {
    let publisher = node.publisher::<M>(&probe.ping_key(node)?, probe.qos())?;
    let pong = node.subscriber::<M>(&probe.pong_key(node)?, Delivery::Fifo(64))?;
    // Let the new declarations reach the echo before timing anything.
    let warmup = 50;
    let (mut rtts, mut lost) = (Vec::with_capacity(n), 0);
    let bytes = bus::cdr::encode(&template)?.len();
    for i in 0..warmup + n {
        let next = Instant::now() + spacing;
        let mut msg = template.clone();
        publisher.publish(&mut msg)?;
        let stamp = msg.header().stamp;
        let sent = Instant::now();
        let deadline = sent + Duration::from_secs(1);
        let matched = loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match pong.recv_timeout(left) {
                Some(r) if r.msg.header().stamp == stamp => break Some(r.arrived),
                Some(_) => continue, // a late pong of an earlier ping
                None => break None,
            }
        };
        if i >= warmup {
            match matched {
                Some(arrived) => rtts.push(arrived.duration_since(sent).as_secs_f64() * 1e6),
                None => lost += 1,
            }
            bar.inc(1);
        }
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
    }
    Ok(Measured {
        lost,
        rtts_us: rtts,
        bytes,
    })
}

pub fn run(a: BenchArgs) -> Result<()> {
    let port = free_loopback_port()?;
    let endpoint = loopback_endpoint(port);
    let node = Node::open(BENCH_NODE, &SessionConfig::listening_on(port))?;
    let watch = node.watch_alive()?;
    let _alive = node.declare_alive()?;
    let _echo = Echo::start(endpoint)?;
    if !watch.wait_for(ECHO_NODE, true, Duration::from_secs(30)) {
        bail!("the echo process did not come up");
    }

    let paced = Duration::from_secs_f64(1.0 / a.rate_hz);
    let runs = [(Duration::ZERO, a.samples), (paced, a.paced_samples)];
    let total = runs.iter().map(|(_, n)| n).sum::<usize>() * Probe::ALL.len();
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{msg:>24} [{bar:30}] {pos}/{len} round trips")
            .expect("valid template"),
    );
    let mut rows = Vec::new();
    for probe in Probe::ALL {
        for (spacing, n) in runs {
            let label = if spacing.is_zero() {
                "back to back".to_string()
            } else {
                format!("{:.0} Hz", a.rate_hz)
            };
            bar.set_message(format!("{} {label}", probe.name()));
            let m = match probe {
                Probe::Image => round_trips(&node, probe, image_probe(), n, spacing, &bar)?,
                Probe::Command => round_trips(&node, probe, command_probe(), n, spacing, &bar)?,
            };
            let Some(rtt_us) = Percentiles::of(&m.rtts_us) else {
                bail!("no {} round trip completed", probe.name());
            };
            rows.push(Row {
                payload: probe.name(),
                bytes: m.bytes,
                spacing: label,
                lost: m.lost,
                rtt_us,
            });
        }
    }
    bar.finish_and_clear();

    println!("Round-trip latency over Zenoh, two processes on loopback (decode + re-encode at the echo)\n");
    println!(
        "| payload | CDR bytes | spacing | samples | lost | p50 us | p90 us | p99 us | max us |"
    );
    println!("|---|---:|---|---:|---:|---:|---:|---:|---:|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {} | {:.0} | {:.0} | {:.0} | {:.0} |",
            r.payload,
            r.bytes,
            r.spacing,
            r.rtt_us.n,
            r.lost,
            r.rtt_us.p50,
            r.rtt_us.p90,
            r.rtt_us.p99,
            r.rtt_us.max
        );
    }
    if a.json {
        println!("{}", serde_json::json!({ "bus_rtt": rows }));
    }
    Ok(())
}
