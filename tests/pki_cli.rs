//! `stack pki` as the README runs it: `init` makes the CA and the stack's identities with private keys
//! only their owner reads, `issue` adds one for another machine, `list` names them with their roles, and
//! a second `init` over the first is refused.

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
