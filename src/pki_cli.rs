//! `stack pki`: the robot's certificate authority and node identities (`bus::pki`). `init` makes the CA
//! and the robot-side identities; `issue` one more for another machine (copy `ca.pem` and
//! `nodes/<name>/` there, never `ca.key`); `list` what was issued.

use std::path::PathBuf;

use anyhow::Result;
use bus::pki::{Pki, Role, LOCAL_IDENTITIES};
use clap::{Args, Subcommand};

#[derive(Args, Debug, Clone)]
pub struct PkiDir {
    /// The PKI directory.
    #[arg(long, env = "TIDYBOT_PKI", default_value = "pki")]
    pub dir: PathBuf,
}

#[derive(Subcommand, Debug, Clone)]
pub enum PkiCommand {
    /// Make the robot's CA and the identities of the stack's processes (`bus::pki::LOCAL_IDENTITIES`: sim,
    /// base, arm, executor, recorder, policy, eval, teleop, replay, operator and the bus tools).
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
            Pki::init(&dir.dir, &robot)?.issue_local_identities()?;
            eprintln!(
                "{robot}'s CA and {} identities in {}",
                LOCAL_IDENTITIES.len(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_process_of_the_stack_has_an_identity_with_the_role_it_needs() {
        let role = |name: &str| {
            LOCAL_IDENTITIES
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, r)| *r)
        };
        for (name, wanted) in [
            (sim::server::NODE_NAME, Role::Driver),
            (executor::node::NODE_NAME, Role::Controller),
            (policy::serve::NODE_NAME, Role::Controller),
            (replay::recorder::NODE_NAME, Role::Viewer),
            (replay::drive::CONTROLLER, Role::Station),
            (teleop::station::CONTROLLER, Role::Station),
            (crate::session::EVAL_NODE, Role::Operator),
        ] {
            assert_eq!(role(name), Some(wanted), "{name}");
        }
    }
}
