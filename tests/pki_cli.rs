//! `stack pki` as the README runs it: `init` makes the CA and the stack's identities with private keys
//! only their owner reads, `issue` adds one for another machine, `list` names them with their roles, and
//! a second `init` over the first is refused. A daemon with `--insecure` off loopback, or with no PKI on a
//! network address, refuses to start; on loopback its first start makes the default PKI.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;

fn stack(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stack"))
        .args(args)
        .output()
        .expect("stack runs")
}

#[test]
fn pki_init_issue_and_list_as_the_readme_says() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("pki");
    let dir = dir.to_str().unwrap();
    let init = stack(&["pki", "init", "--dir", dir]);
    assert!(
        init.status.success(),
        "{}",
        String::from_utf8_lossy(&init.stderr)
    );
    let issue = stack(&["pki", "issue", "laptop", "--role", "viewer", "--dir", dir]);
    assert!(
        issue.status.success(),
        "{}",
        String::from_utf8_lossy(&issue.stderr)
    );
    let list = stack(&["pki", "list", "--dir", dir]);
    let listed = String::from_utf8(list.stdout).unwrap();
    for line in [
        "sim\tdriver",
        "arm\tdaemon",
        "executor\tcontroller",
        "eval\toperator",
        "laptop\tviewer",
    ] {
        assert!(
            listed.lines().any(|l| l == line),
            "{line} missing from:\n{listed}"
        );
    }
    for key in ["ca.key", "nodes/laptop/key.pem", "nodes/policy/key.pem"] {
        let mode = std::fs::metadata(tmp.path().join("pki").join(key))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "{key}");
    }
    let again = stack(&["pki", "init", "--dir", dir]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already holds a CA"));
    // An unknown role is a clap error, not a panic.
    let bad = stack(&["pki", "issue", "x", "--role", "god", "--dir", dir]);
    assert_eq!(bad.status.code(), Some(2));
}

/// A workspace binary built next to `stack`.
fn sibling(name: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_BIN_EXE_stack")).with_file_name(name)
}

#[test]
fn insecure_off_loopback_is_refused_and_without_it_a_first_start_makes_the_default_pki() {
    let home = tempfile::tempdir().unwrap();
    let port = bus::session::free_loopback_port().unwrap();
    let run = |args: &[&str]| {
        Command::new(sibling("sim"))
            .args(args)
            .env("TIDYBOT_HOME", home.path())
            .env_remove("TIDYBOT_PKI")
            .env_remove("TIDYBOT_INSECURE")
            .output()
            .expect("sim runs")
    };
    // `--insecure` on loopback wins over a PKI named in the environment (as a launcher's children get it).
    let local = bus::session::loopback_endpoint(port);
    let plain = Command::new(sibling("sim"))
        .args([
            "serve",
            "--insecure",
            "--listen",
            &local,
            "--max-wall-s",
            "1",
        ])
        .env("TIDYBOT_HOME", home.path())
        .env("TIDYBOT_PKI", home.path().join("elsewhere"))
        .output()
        .expect("sim runs");
    assert!(
        plain.status.success(),
        "{}",
        String::from_utf8_lossy(&plain.stderr)
    );
    let everywhere = format!("tcp/0.0.0.0:{port}");
    let refused = run(&[
        "serve",
        "--insecure",
        "--listen",
        &everywhere,
        "--max-wall-s",
        "5",
    ]);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success(), "{stderr}");
    assert!(stderr.contains("loopback only"), "{stderr}");
    // Secure, on another machine's address, with no PKI: refused too, saying where one comes from.
    let remote = run(&["serve", "--listen", &everywhere, "--max-wall-s", "5"]);
    let stderr = String::from_utf8_lossy(&remote.stderr);
    assert!(!remote.status.success(), "{stderr}");
    assert!(stderr.contains("stack pki issue"), "{stderr}");
    assert!(
        !home.path().join("pki").exists(),
        "no CA made for a networked robot"
    );
    // On loopback the first start makes the default PKI, with every identity of the stack.
    let first = run(&["serve", "--listen", &local, "--max-wall-s", "1"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let pki = bus::pki::Pki::open(&home.path().join("pki")).unwrap();
    assert_eq!(
        pki.identities().unwrap().len(),
        bus::pki::LOCAL_IDENTITIES.len()
    );
}
