//! `fmrl security create-keystore | create-enclave | create-permission | check`: an SROS2
//! keystore without a ROS installation, with each node's permissions drawn from the topic
//! table (fmrl_node::security).

use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use fmrl_node::security::documents::{Domains, Grant};
use fmrl_node::security::{enclave, keystore::Keystore};
use serde::Serialize;

use super::print_json;

/// `fmrl security` subcommands.
#[derive(Subcommand)]
pub enum SecurityCommand {
    /// A new keystore: one CA for identities and permissions, and the signed governance.
    CreateKeystore(KeystoreArgs),
    /// A new enclave: its identity (CN=NAME) and its least-privilege permissions.
    CreateEnclave(EnclaveArgs),
    /// (Re)write and sign an enclave's permissions, e.g. after the topic table changed.
    CreatePermission(EnclaveArgs),
    /// Check an enclave's files as a node does before it starts.
    Check(CheckArgs),
}

impl SecurityCommand {
    /// Whether the command prints JSON.
    pub fn json(&self) -> bool {
        match self {
            SecurityCommand::CreateKeystore(a) => a.domains.json,
            SecurityCommand::CreateEnclave(a) | SecurityCommand::CreatePermission(a) => {
                a.domains.json
            }
            SecurityCommand::Check(a) => a.json,
        }
    }
}

/// Which domains the documents cover, and the output.
#[derive(Args)]
pub struct DomainArgs {
    /// The DDS domain the documents allow (default: ROS_DOMAIN_ID, else 0, as `ros2 security`).
    #[arg(long, conflicts_with = "any_domain")]
    pub domain_id: Option<u16>,
    /// Allow every ROS domain (0 to 232) instead of one.
    #[arg(long)]
    pub any_domain: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl DomainArgs {
    fn domains(&self) -> anyhow::Result<Domains> {
        Ok(if self.any_domain {
            Domains::Any
        } else {
            Domains::One(super::ros_domain(self.domain_id)?)
        })
    }
}

/// Arguments of `fmrl security create-keystore`.
#[derive(Args)]
pub struct KeystoreArgs {
    /// The keystore's folder (created).
    pub dir: PathBuf,
    #[command(flatten)]
    pub domains: DomainArgs,
}

/// Arguments of `fmrl security create-enclave` and `create-permission`.
#[derive(Args)]
pub struct EnclaveArgs {
    /// The keystore's folder.
    pub dir: PathBuf,
    /// The enclave: the node's fully qualified name, e.g. /fmrl/learner.
    pub name: String,
    /// The node kind whose topics it may use (default: the kind the name's last part says,
    /// e.g. diagnoser for /fmrl/diagnoser_1).
    #[arg(long)]
    pub kind: Option<String>,
    #[command(flatten)]
    pub domains: DomainArgs,
}

/// Arguments of `fmrl security check`.
#[derive(Args)]
pub struct CheckArgs {
    /// The keystore's folder.
    pub dir: PathBuf,
    /// The enclave.
    pub name: String,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct EnclaveReport<'a> {
    keystore: String,
    enclave: &'a str,
    dir: String,
    publish: &'a [String],
    subscribe: &'a [String],
}

/// Runs one `fmrl security` subcommand.
pub fn run(command: SecurityCommand) -> anyhow::Result<()> {
    match command {
        SecurityCommand::CreateKeystore(a) => {
            let ks = Keystore::at(&a.dir);
            ks.create(a.domains.domains()?)
                .with_context(|| format!("cannot create the keystore {}", a.dir.display()))?;
            if a.domains.json {
                print_json(&serde_json::json!({ "keystore": a.dir.display().to_string() }))
            } else {
                println!("keystore {} created", a.dir.display());
                Ok(())
            }
        }
        SecurityCommand::CreateEnclave(a) => {
            let ks = Keystore::at(&a.dir);
            let grant = ks
                .create_enclave(&a.name, a.kind.as_deref(), a.domains.domains()?)
                .with_context(|| format!("cannot create enclave {}", a.name))?;
            report(&ks, &grant, a.domains.json, "created")
        }
        SecurityCommand::CreatePermission(a) => {
            let ks = Keystore::at(&a.dir);
            let grant = ks
                .create_permission(&a.name, a.kind.as_deref(), a.domains.domains()?)
                .with_context(|| format!("cannot write the permissions of {}", a.name))?;
            report(&ks, &grant, a.domains.json, "permissions written")
        }
        SecurityCommand::Check(a) => {
            let dir = Keystore::at(&a.dir).enclave_dir(&a.name);
            enclave::check(&dir).with_context(|| format!("enclave {} is not usable", a.name))?;
            if a.json {
                print_json(
                    &serde_json::json!({ "enclave": a.name, "dir": dir.display().to_string(), "ok": true }),
                )
            } else {
                println!(
                    "enclave {} ({}): every file present, valid and signed by its CA",
                    a.name,
                    dir.display()
                );
                Ok(())
            }
        }
    }
}

fn report(ks: &Keystore, grant: &Grant, json: bool, what: &str) -> anyhow::Result<()> {
    let dir = ks.enclave_dir(&grant.enclave);
    if json {
        return print_json(&EnclaveReport {
            keystore: ks.root().display().to_string(),
            enclave: &grant.enclave,
            dir: dir.display().to_string(),
            publish: &grant.publish,
            subscribe: &grant.subscribe,
        });
    }
    println!("enclave {} {what} in {}", grant.enclave, dir.display());
    println!("  publishes: {}", grant.publish.join(" "));
    println!("  subscribes: {}", grant.subscribe.join(" "));
    Ok(())
}
