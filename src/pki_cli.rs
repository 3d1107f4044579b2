//! `stack pki`: the robot's certificate authority and node identities (`bus::pki`). `init` makes the CA
//! and the robot-side identities; `issue` one more for another machine (copy `ca.pem` and
//! `nodes/<name>/` there, never `ca.key`); `list` what was issued.

use std::path::PathBuf;

use anyhow::Result;
use bus::pki::{Pki, Role};
use clap::{Args, Subcommand};

/// The identities `init` makes: the robot's own processes, and those of the stack's other nodes as one
/// machine runs them all (`stack eval`'s operator and policy server).
pub const STACK_IDENTITIES: [(&str, Role); 7] = [
    ("sim", Role::Driver),
    ("base", Role::Daemon),
    ("arm", Role::Daemon),
    ("executor", Role::Controller),
    (replay::recorder::NODE_NAME, Role::Viewer),
    (policy::serve::NODE_NAME, Role::Controller),
    ("eval", Role::Operator),
];

#[derive(Args, Debug, Clone)]
pub struct PkiDir {
    /// The PKI directory.
    #[arg(long, env = "TIDYBOT_PKI", default_value = "pki")]
    pub dir: PathBuf,
}

#[derive(Subcommand, Debug, Clone)]
pub enum PkiCommand {
    /// Make the robot's CA and the identities of the stack's processes (sim, base, arm, executor, recorder,
    /// policy, eval).
    Init {
        #[command(flatten)]
        dir: PkiDir,
        #[arg(long, default_value = bus::keys::DEFAULT_ROBOT)]
        robot: String,
    },
    /// Issue (or re-issue, with a new key) identity NAME with ROLE.
    Issue {
        name: String,
        #[arg(long, value_enum)]
        role: Role,
        #[command(flatten)]
        dir: PkiDir,
    },
    /// Every identity issued, with its role.
    List {
        #[command(flatten)]
        dir: PkiDir,
    },
}

pub fn run(command: PkiCommand) -> Result<()> {
    match command {
        PkiCommand::Init { dir, robot } => {
            let pki = Pki::init(&dir.dir, &robot)?;
            for (name, role) in STACK_IDENTITIES {
                pki.issue(name, role)?;
            }
            eprintln!(
                "{robot}'s CA and {} identities in {}",
                STACK_IDENTITIES.len(),
                dir.dir.display()
            );
        }
        PkiCommand::Issue { name, role, dir } => {
            let id = Pki::open(&dir.dir)?.issue(&name, role)?;
            eprintln!(
                "{name} ({role:?}): {} and {} (with {})",
                id.certificate.display(),
                id.private_key.display(),
                id.ca_certificate.display()
            );
        }
        PkiCommand::List { dir } => {
            for (name, role) in Pki::open(&dir.dir)?.identities()? {
                println!("{name}\t{}", format!("{role:?}").to_lowercase());
            }
        }
    }
    Ok(())
}
