//! DDS Security as SROS2 sets it up: a keystore of one CA, an enclave per node with its own
//! identity and least-privilege permissions (from the topic table), a governance that lets
//! no unauthenticated participant in and encrypts everything; and the participant every fmrl
//! process starts, secured when ROS's variables say so.
//!
//! RustDDS's builtin plugins do the work on the wire (PKI-DH authentication, permissions
//! access control, AES-GCM). This module writes their files ([`keystore`], [`documents`]),
//! picks the enclave by rcl's rules and checks its files first ([`enclave`]).

pub mod documents;
pub mod enclave;
pub mod keystore;

use std::path::{Path, PathBuf};

/// Why a keystore could not be written, or a secured participant not started.
#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    /// A file is missing, unreadable or wrong; the message says which and how.
    #[error("{}: {problem}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// `ROS_SECURITY_ENABLE=true` without a keystore.
    #[error("ROS_SECURITY_ENABLE is true but ROS_SECURITY_KEYSTORE is not set: point it at a keystore (`fmrl security create-keystore DIR`)")]
    NoKeystoreVar,
    /// No keystore at the folder.
    #[error("{} is not a keystore (no CA or governance): create it with `fmrl security create-keystore {}`", .0.display(), .0.display())]
    NoKeystore(PathBuf),
    /// A keystore already there.
    #[error("{} already holds (part of) a keystore; its CA is kept (remove the folder to start over)", .0.display())]
    KeystoreExists(PathBuf),
    /// The enclave's folder is missing (under Enforce, or when writing its permissions).
    #[error("enclave {enclave}: no folder {} (create it with `fmrl security create-enclave KEYSTORE {enclave}`)", dir.display())]
    NoEnclave {
        /// The enclave.
        enclave: String,
        /// Where its folder should be.
        dir: PathBuf,
    },
    /// A bad enclave name or node kind.
    #[error(transparent)]
    Grant(#[from] documents::GrantError),
    /// OpenSSL failed.
    #[error("OpenSSL: {0}")]
    OpenSsl(#[from] openssl::error::ErrorStack),
}

impl SecurityError {
    fn file(path: &Path, problem: impl Into<String>) -> SecurityError {
        SecurityError::File { path: path.to_path_buf(), problem: problem.into() }
    }

    fn io(path: &Path, e: std::io::Error) -> SecurityError {
        SecurityError::file(path, e.to_string())
    }
}

/// The DDS participant of a process on `domain_id` (advertising loopback only when
/// `localhost_only`), secured with `enclave`'s files when given.
pub fn participant(
    domain_id: u16,
    localhost_only: bool,
    enclave: Option<&enclave::CheckedEnclave>,
) -> rustdds::dds::CreateResult<rustdds::DomainParticipant> {
    let mut builder = rustdds::DomainParticipantBuilder::new(domain_id);
    if localhost_only {
        // Advertise loopback only: same-host peers then get loopback's large datagrams, so
        // batches of 256 states travel unfragmented (RustDDS fragments above the interface MTU).
        builder = builder.with_only_networks([std::net::IpAddr::from([127, 0, 0, 1])]);
    }
    if let Some(e) = enclave {
        // SROS2 keys are unencrypted PKCS#8, so there is no password.
        builder = builder.builtin_security(
            rustdds::DomainParticipantSecurityConfigFiles::with_ros_default_names(
                &e.dir,
                String::new(),
            ),
        );
    }
    builder.build()
}

/// The checked enclave this process runs in (None: unsecured), by ROS's variables and
/// `--enclave`; warns when Permissive falls back to running unsecured.
pub fn enclave_from_env(
    cli_enclave: Option<&str>,
) -> Result<Option<enclave::CheckedEnclave>, SecurityError> {
    let Some(settings) = enclave::settings_from_env(cli_enclave)? else {
        return Ok(None);
    };
    let checked = enclave::resolve(&settings)?;
    if checked.is_none() {
        tracing::warn!(
            enclave = %settings.enclave,
            keystore = %settings.keystore.display(),
            "security is on but the enclave has no folder; running UNSECURED (ROS_SECURITY_STRATEGY is Permissive; set it to Enforce to refuse)"
        );
    }
    Ok(checked)
}
