//! The README's commands, run as a user runs them, so the README cannot drift from the binaries: every line of
//! every ```sh block of README.md. The long-running ones (a trailing `&`, or a daemon's verb) start together
//! on one bus, with a free port in place of 7447 and 8080, and must all come up and keep running; the others
//! run one after another, in README order, in a scratch directory holding a copy of `checkpoints/`, with
//! their sizes made small (at most 2 episodes, 2 training steps) and must exit 0; those that act on a running
//! robot ([`ON_THE_ROBOT`]) run against the long-running ones. A flag declared twice, a
//! renamed flag or a missing verb fails here. A few lines cannot run in a test; each is named with the reason
//! in [`SKIPPED`].

mod common;

use std::io::Read;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Lines that start with these run no binary of ours, or cannot run here: (prefix, why).
const SKIPPED: [(&str, &str); 6] = [
    ("scripts/test.sh", "the test command itself"),
    (
        "scripts/demo.sh",
        "runs the README's demo commands, tested here one by one",
    ),
    (
        "scripts/compare.sh",
        "hours of training (its stages are these commands)",
    ),
    ("source ", "sets up the user's shell"),
    (
        ".venv/bin/rerun",
        "opens the viewer's window (recordings are checked with the rerun CLI elsewhere)",
    ),
    (
        "teleop keys",
        "needs a terminal (tested in teleop/tests/keys.rs)",
    ),
];

/// Binaries and verbs that run until stopped.
const LONG_RUNNING: [(&str, &str); 7] = [
    ("sim", "serve"),
    ("base", "run"),
    ("arm", "run"),
    ("teleop", "web"),
    ("replay", "record"),
    ("policy", "serve"),
    ("executor", "run"),
];

/// The commands of the README's ```sh blocks: continuation lines joined, comments and a trailing `&`
/// removed; with whether the line ended in `&`.
fn sh_commands(readme: &str) -> Vec<(String, bool)> {
    let mut commands = Vec::new();
    let mut in_sh = false;
    let mut pending = String::new();
    for line in readme.lines() {
        let trimmed = line.trim();
        if trimmed.starts_with("```") {
            in_sh = !in_sh && trimmed == "```sh";
            continue;
        }
        if !in_sh {
            continue;
        }
        let code = match line.find(" #") {
            Some(i) => &line[..i],
            None if trimmed.starts_with('#') => "",
            None => line,
        };
        let code = code.trim();
        if let Some(head) = code.strip_suffix('\\') {
            pending.push_str(head.trim());
            pending.push(' ');
            continue;
        }
        pending.push_str(code);
        let command = std::mem::take(&mut pending).trim().to_string();
        if command.is_empty() {
            continue;
        }
        match command.strip_suffix('&') {
            Some(head) => commands.push((head.trim().to_string(), true)),
            None => commands.push((command, false)),
        }
    }
    commands
}

/// The README's sizes made small enough for a test: at most 2 episodes, 2 training steps.
fn shrink(args: &[String]) -> Vec<String> {
    let mut out = args.to_vec();
    for i in 1..out.len() {
        let limit = match out[i - 1].as_str() {
            "--episodes" => 2,
            "--steps" => 2,
            _ => continue,
        };
        if let Ok(n) = out[i].parse::<u64>() {
            out[i] = n.min(limit).to_string();
        }
    }
    out
}

/// A child whose stderr is read as it comes (a full pipe would stall it), killed when dropped.
struct Running {
    what: String,
    child: Child,
    stderr: Option<std::thread::JoinHandle<String>>,
}

impl Running {
    /// What it wrote on stderr; call once it has exited (or been killed).
    fn stderr(&mut self) -> String {
        self.stderr
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(args: &[String], cwd: &Path, stdout: Stdio) -> Running {
    let mut child = common::command(&common::binary(&args[0]))
        .args(&args[1..])
        .current_dir(cwd)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{} starts: {e}", args[0]));
    let mut pipe = child.stderr.take().unwrap();
    let stderr = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = pipe.read_to_string(&mut text);
        text
    });
    Running {
        what: args.join(" "),
        child,
        stderr: Some(stderr),
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// Commands that act on a running robot: run once the long-running ones are up, in README order.
const ON_THE_ROBOT: [&str; 2] = ["stack estop", "replay bag"];

/// Commands that start a whole session of their own (its own router): each runs alone on a free port
/// (in place of its `--port`), must say it is up, and must stop cleanly on SIGTERM. With `--print` they
/// only print the plan (finite).
const SESSIONS: &str = "stack up";

/// The README's commands by kind, with their arguments: long-running, those that act on the running robot,
/// the others (finite); and what is skipped, with why.
struct Sorted {
    long: Vec<Vec<String>>,
    sessions: Vec<Vec<String>>,
    on_the_robot: Vec<Vec<String>>,
    finite: Vec<Vec<String>>,
    skipped: Vec<String>,
}

fn sorted(readme: &str, hub: &str, http: &str) -> Sorted {
    let (mut long, mut finite, mut skipped) = (Vec::new(), Vec::new(), Vec::new());
    let (mut on_the_robot, mut sessions) = (Vec::new(), Vec::new());
    for (command, background) in sh_commands(readme) {
        if let Some((_, why)) = SKIPPED.iter().find(|(p, _)| command.starts_with(p)) {
            skipped.push(format!("{command}: {why}"));
            continue;
        }
        let command = command
            .replace("tcp/127.0.0.1:7447", hub)
            .replace("127.0.0.1:8080", http);
        let args: Vec<String> = command.split_whitespace().map(String::from).collect();
        let daemon = LONG_RUNNING
            .iter()
            .any(|(b, v)| args[0] == *b && args.get(1).map(String::as_str) == Some(*v));
        if command.starts_with(SESSIONS) && !args.iter().any(|a| a == "--print") {
            sessions.push(args);
        } else if background || daemon {
            long.push(args);
        } else if ON_THE_ROBOT.iter().any(|p| command.starts_with(p)) {
            on_the_robot.push(args);
        } else {
            finite.push(shrink(&args));
        }
    }
    Sorted {
        long,
        sessions,
        on_the_robot,
        finite,
        skipped,
    }
}

/// Runs `args` to its end (at most `limit`); its exit status and stderr.
fn run_to_end(args: &[String], cwd: &Path, limit: Duration) -> (std::process::ExitStatus, String) {
    let mut run = start(args, cwd, Stdio::null());
    let status = common::wait_for_exit(&mut run.child, limit, &run.what);
    (status, run.stderr())
}

fn readme() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap()
}

#[test]
fn the_readme_s_blocks_are_read_as_a_user_types_them() {
    let text = "text\n```sh\na run --x 1 \\\n    --y 2   # a comment\n# only a comment\nb serve --p tcp/127.0.0.1:7447 &\n```\n```\nnot sh\n```\n";
    assert_eq!(
        sh_commands(text),
        vec![
            ("a run --x 1 --y 2".to_string(), false),
            ("b serve --p tcp/127.0.0.1:7447".to_string(), true)
        ]
    );
    let args: Vec<String> = "stack eval --episodes 50 --steps 1200 --seed 100"
        .split_whitespace()
        .map(String::from)
        .collect();
    assert_eq!(
        shrink(&args).join(" "),
        "stack eval --episodes 2 --steps 2 --seed 100"
    );
    // The README has commands of both kinds, and each skip names a line that is there.
    let Sorted {
        long,
        sessions,
        on_the_robot,
        finite,
        skipped,
    } = sorted(&readme(), "tcp/127.0.0.1:1", "127.0.0.1:2");
    assert!(long.len() >= 5 && finite.len() >= 10, "{long:?} {finite:?}");
    assert!(!sessions.is_empty(), "{sessions:?}");
    assert_eq!(on_the_robot.len(), 3, "{on_the_robot:?}");
    for (prefix, _) in SKIPPED {
        assert!(
            skipped.iter().any(|s| s.starts_with(prefix)),
            "README.md no longer has `{prefix}`: drop it from SKIPPED"
        );
    }
}

#[test]
fn the_long_running_commands_come_up_together_on_one_bus() {
    let port = bus::session::free_loopback_port().unwrap();
    let hub = format!("tcp/127.0.0.1:{port}");
    let http = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let http_address = http.local_addr().unwrap().to_string();
    drop(http);
    let Sorted {
        long, on_the_robot, ..
    } = sorted(&readme(), &hub, &http_address);
    let scratch = tempfile::tempdir().unwrap();
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints"),
        &scratch.path().join("checkpoints"),
    );
    // The router first (the README starts it first); the clients retry it for a while.
    let mut running: Vec<Running> = Vec::new();
    for args in &long {
        running.push(start(args, scratch.path(), Stdio::null()));
        if running.len() == 1 {
            std::thread::sleep(Duration::from_millis(500));
        }
    }
    let observer = common::client_when_up("viewer", port, Duration::from_secs(60));
    let alive = observer.watch_alive().unwrap();
    let expected = [
        "sim", "base", "arm", "teleop", "recorder", "policy", "executor",
    ];
    let deadline = Instant::now() + Duration::from_secs(60);
    while !expected.iter().all(|n| alive.is_alive(n)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    let mut problems = Vec::new();
    for r in &mut running {
        if let Some(status) = r.child.try_wait().unwrap() {
            let stderr = r.stderr();
            problems.push(format!("`{}` exited ({status}):\n{stderr}", r.what));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n\n"));
    let missing: Vec<&&str> = expected.iter().filter(|n| !alive.is_alive(n)).collect();
    assert!(missing.is_empty(), "never came up: {missing:?}");
    for args in &on_the_robot {
        let (status, stderr) = run_to_end(args, scratch.path(), Duration::from_secs(120));
        assert!(
            status.success() && !stderr.contains("panicked"),
            "`{}` failed ({status}):\n{stderr}",
            args.join(" ")
        );
    }
}

#[test]
fn every_other_command_runs_to_a_clean_exit() {
    let finite = sorted(&readme(), "tcp/127.0.0.1:7447", "127.0.0.1:8080").finite;
    let scratch = tempfile::tempdir().unwrap();
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints"),
        &scratch.path().join("checkpoints"),
    );
    for args in &finite {
        let (status, stderr) = run_to_end(args, scratch.path(), Duration::from_secs(600));
        assert!(
            status.success() && !stderr.contains("panicked"),
            "`{}` failed ({status}):\n{stderr}",
            args.join(" ")
        );
    }
}

#[test]
fn every_session_comes_up_alone_and_stops_on_sigterm() {
    use std::io::BufRead;
    let sessions = sorted(&readme(), "tcp/127.0.0.1:7447", "127.0.0.1:8080").sessions;
    let scratch = tempfile::tempdir().unwrap();
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints"),
        &scratch.path().join("checkpoints"),
    );
    for args in &sessions {
        let mut args = args.clone();
        let port = bus::session::free_loopback_port().unwrap().to_string();
        match args.iter().position(|a| a == "--port") {
            Some(i) => args[i + 1] = port,
            None => args.extend(["--port".to_string(), port]),
        }
        let mut run = start(&args, scratch.path(), Stdio::piped());
        let stdout = run.child.stdout.take().unwrap();
        let first = std::io::BufReader::new(stdout).lines().next();
        let up = first.and_then(Result::ok).unwrap_or_default();
        if !up.contains("\"up\":true") {
            let _ = run.child.kill();
            let _ = run.child.wait();
            let stderr = run.stderr();
            panic!("`{}` never came up ({up}):\n{stderr}", run.what);
        }
        // SAFETY: the pid of a child not yet waited for.
        unsafe { libc::kill(run.child.id() as i32, libc::SIGTERM) };
        let status = common::wait_for_exit(&mut run.child, Duration::from_secs(30), &run.what);
        let stderr = run.stderr();
        assert!(
            status.success() && !stderr.contains("panicked"),
            "`{}` did not stop cleanly ({status}):\n{stderr}",
            run.what
        );
    }
}
