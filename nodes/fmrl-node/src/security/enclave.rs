//! Which enclave a node runs in, by ROS's rules (rcl's `rcl_get_security_options_from_environment`),
//! and a check of its files before DDS reads them, so a bad keystore is refused with the file
//! and the problem named rather than a handshake that silently never completes.
//!
//! - `ROS_SECURITY_ENABLE=true` turns security on (any other value: off).
//! - `ROS_SECURITY_STRATEGY=Enforce` refuses to start without the enclave's folder; anything
//!   else is Permissive: a missing folder means running unsecured, with a warning.
//! - The enclave is `ROS_SECURITY_ENCLAVE_OVERRIDE` if set, else `--ros-args --enclave`, else `/`.
//! - Its folder is `$ROS_SECURITY_KEYSTORE/enclaves/<enclave>`.
//!
//! Under either strategy, files that exist but are wrong (a certificate of another CA, an
//! expired one, a document altered after signing) refuse the start: that is an attack or a
//! mistake, never a reason to run in the clear.

use super::keystore::{Keystore, ENCLAVE_FILES};
use super::SecurityError;
use openssl::asn1::Asn1Time;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::PKey;
use openssl::stack::Stack;
use openssl::x509::store::X509StoreBuilder;
use openssl::x509::X509;
use std::path::{Path, PathBuf};

/// The variables rcl reads.
pub const ENABLE: &str = "ROS_SECURITY_ENABLE";
/// `Enforce` or `Permissive`.
pub const STRATEGY: &str = "ROS_SECURITY_STRATEGY";
/// The keystore's root.
pub const KEYSTORE: &str = "ROS_SECURITY_KEYSTORE";
/// An enclave that wins over `--enclave`.
pub const ENCLAVE_OVERRIDE: &str = "ROS_SECURITY_ENCLAVE_OVERRIDE";

/// The variables that run a node secured with `keystore` under Enforce, in the enclave its
/// `--enclave` names: what `fmrl launch --keystore`, its launch files and `fmrl bench` set.
pub fn enforcing(keystore: &Path) -> [(&'static str, String); 3] {
    [
        (ENABLE, "true".into()),
        (STRATEGY, "Enforce".into()),
        (KEYSTORE, keystore.display().to_string()),
    ]
}

/// What to do when the enclave's folder is missing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    /// Refuse to start.
    Enforce,
    /// Start unsecured, with a warning.
    Permissive,
}

/// The security settings of one process, read from its environment and `--enclave`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Settings {
    /// The keystore.
    pub keystore: PathBuf,
    /// The enclave's name.
    pub enclave: String,
    /// The strategy.
    pub strategy: Strategy,
}

/// The settings `env` (a variable lookup) and `--enclave` give: None when security is off.
pub fn settings(
    env: impl Fn(&str) -> Option<String>,
    cli_enclave: Option<&str>,
) -> Result<Option<Settings>, SecurityError> {
    if env(ENABLE).as_deref() != Some("true") {
        return Ok(None);
    }
    let strategy = match env(STRATEGY).as_deref() {
        Some("Enforce") => Strategy::Enforce,
        _ => Strategy::Permissive,
    };
    let keystore = env(KEYSTORE).filter(|k| !k.is_empty()).ok_or(SecurityError::NoKeystoreVar)?;
    let enclave = env(ENCLAVE_OVERRIDE)
        .filter(|e| !e.is_empty())
        .or_else(|| cli_enclave.map(str::to_string))
        .unwrap_or_else(|| "/".into());
    Ok(Some(Settings { keystore: keystore.into(), enclave, strategy }))
}

/// The settings of this process.
pub fn settings_from_env(cli_enclave: Option<&str>) -> Result<Option<Settings>, SecurityError> {
    settings(|k| std::env::var(k).ok(), cli_enclave)
}

/// The folder of files a secured participant starts from, checked.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CheckedEnclave {
    /// The folder.
    pub dir: PathBuf,
    /// The enclave's name.
    pub enclave: String,
}

/// The enclave to start with under `settings`: None means run unsecured (Permissive, and the
/// enclave's folder is missing; the caller warns).
pub fn resolve(settings: &Settings) -> Result<Option<CheckedEnclave>, SecurityError> {
    let dir = Keystore::at(&settings.keystore).enclave_dir(&settings.enclave);
    if !dir.is_dir() {
        return match settings.strategy {
            Strategy::Permissive => Ok(None),
            Strategy::Enforce => {
                Err(SecurityError::NoEnclave { enclave: settings.enclave.clone(), dir })
            }
        };
    }
    check(&dir)?;
    Ok(Some(CheckedEnclave { dir, enclave: settings.enclave.clone() }))
}

/// Checks an enclave folder as the DDS Security plugins will, naming the first file that
/// fails: every file present; the certificates PEM and within their validity; the identity
/// issued by the identity CA with the matching private key; governance and permissions
/// signed by the permissions CA and unchanged since.
pub fn check(dir: &Path) -> Result<(), SecurityError> {
    for file in ENCLAVE_FILES {
        let path = dir.join(file);
        if !path.is_file() {
            return Err(SecurityError::file(
                &path,
                "is missing (create the enclave with `fmrl security create-enclave`)",
            ));
        }
    }
    let identity_ca = load_cert(&dir.join("identity_ca.cert.pem"))?;
    let permissions_ca = load_cert(&dir.join("permissions_ca.cert.pem"))?;
    let cert_path = dir.join("cert.pem");
    let cert = load_cert(&cert_path)?;
    let ca_key = identity_ca.public_key()?;
    if !cert.verify(&ca_key)? || cert.issuer_name().try_cmp(identity_ca.subject_name())?.is_ne() {
        return Err(SecurityError::file(
            &cert_path,
            format!(
                "is not issued by identity_ca.cert.pem ({}): a certificate from another CA",
                subject(&identity_ca)
            ),
        ));
    }
    let key_path = dir.join("key.pem");
    let key = PKey::private_key_from_pem(&read(&key_path)?)
        .map_err(|e| SecurityError::file(&key_path, format!("is not a PEM private key: {e}")))?;
    if !cert.public_key()?.public_eq(&key) {
        return Err(SecurityError::file(&key_path, "does not belong to cert.pem"));
    }
    for file in ["governance.p7s", "permissions.p7s"] {
        verify_signed(&dir.join(file), &permissions_ca)?;
    }
    Ok(())
}

fn read(path: &Path) -> Result<Vec<u8>, SecurityError> {
    std::fs::read(path).map_err(|e| SecurityError::io(path, e))
}

fn subject(cert: &X509) -> String {
    cert.subject_name()
        .entries()
        .filter_map(|e| e.data().to_string().ok())
        .collect::<Vec<_>>()
        .join(",")
}

/// A PEM certificate, refused unless valid now.
fn load_cert(path: &Path) -> Result<X509, SecurityError> {
    let cert = X509::from_pem(&read(path)?)
        .map_err(|e| SecurityError::file(path, format!("is not a PEM certificate: {e}")))?;
    let now = Asn1Time::days_from_now(0)?;
    if cert.not_after() < now {
        return Err(SecurityError::file(path, format!("expired on {}", cert.not_after())));
    }
    if cert.not_before() > now {
        return Err(SecurityError::file(
            path,
            format!("is not valid before {}", cert.not_before()),
        ));
    }
    Ok(cert)
}

/// Verifies an S/MIME-signed document against `ca`.
fn verify_signed(path: &Path, ca: &X509) -> Result<(), SecurityError> {
    let bytes = read(path)?;
    let (signed, content) = Pkcs7::from_smime(&bytes)
        .map_err(|e| SecurityError::file(path, format!("is not an S/MIME signed document: {e}")))?;
    let mut store = X509StoreBuilder::new()?;
    store.add_cert(ca.clone())?;
    let store = store.build();
    let mut out = Vec::new();
    let no_extra_certs = Stack::new()?;
    signed
        .verify(&no_extra_certs, &store, content.as_deref(), Some(&mut out), Pkcs7Flags::TEXT)
        .map_err(|e| {
            SecurityError::file(
                path,
                format!("does not verify against permissions_ca.cert.pem ({}): altered after signing, or signed by another CA ({e})", subject(ca)),
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> =
            pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |k| map.get(k).cloned()
    }

    #[test]
    fn settings_follow_rcl() {
        assert_eq!(settings(env(&[]), Some("/a")).unwrap(), None);
        assert_eq!(
            settings(env(&[(ENABLE, "True")]), None).unwrap(),
            None,
            "rcl wants exactly 'true'"
        );
        assert!(matches!(
            settings(env(&[(ENABLE, "true")]), None),
            Err(SecurityError::NoKeystoreVar)
        ));
        let on = [(ENABLE, "true"), (KEYSTORE, "/ks")];
        let s = settings(env(&on), None).unwrap().unwrap();
        assert_eq!((s.enclave.as_str(), s.strategy), ("/", Strategy::Permissive));
        let s = settings(env(&on), Some("/fmrl/learner")).unwrap().unwrap();
        assert_eq!(s.enclave, "/fmrl/learner");
        let overridden =
            [(ENABLE, "true"), (KEYSTORE, "/ks"), (ENCLAVE_OVERRIDE, "/x"), (STRATEGY, "Enforce")];
        let s = settings(env(&overridden), Some("/fmrl/learner")).unwrap().unwrap();
        assert_eq!((s.enclave.as_str(), s.strategy), ("/x", Strategy::Enforce));
    }
}

#[cfg(test)]
mod keystore_tests {
    //! Real keystores in temporary folders: what `check` accepts and what it refuses, with the
    //! file named.
    use super::*;
    use crate::security::documents::Domains;

    fn keystore(dir: &Path, enclave: &str) -> Keystore {
        let ks = Keystore::at(dir);
        ks.create(Domains::One(0)).unwrap();
        ks.create_enclave(enclave, None, Domains::One(0)).unwrap();
        ks
    }

    fn refusal(dir: &Path) -> (PathBuf, String) {
        match check(dir) {
            Err(SecurityError::File { path, problem }) => (path, problem),
            other => panic!("expected a file refusal, got {other:?}"),
        }
    }

    #[test]
    fn a_fresh_enclave_passes_and_a_second_keystore_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = keystore(tmp.path(), "/fmrl/learner");
        check(&ks.enclave_dir("/fmrl/learner")).unwrap();
        assert!(matches!(ks.create(Domains::Any), Err(SecurityError::KeystoreExists(_))));
        // The permissions name the certificate's subject and its validity.
        let xml = std::fs::read_to_string(ks.enclave_dir("/fmrl/learner").join("permissions.xml"))
            .unwrap();
        assert!(xml.contains("CN=/fmrl/learner") && xml.contains("<not_after>20"), "{xml}");
    }

    #[test]
    fn an_identity_from_another_ca_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let ours = keystore(&tmp.path().join("ours"), "/fmrl/learner");
        let theirs = keystore(&tmp.path().join("theirs"), "/fmrl/learner");
        let dir = ours.enclave_dir("/fmrl/learner");
        for file in ["cert.pem", "key.pem"] {
            std::fs::copy(theirs.enclave_dir("/fmrl/learner").join(file), dir.join(file)).unwrap();
        }
        let (path, problem) = refusal(&dir);
        assert!(path.ends_with("cert.pem") && problem.contains("another CA"), "{problem}");
    }

    #[test]
    fn a_document_altered_after_signing_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = keystore(tmp.path(), "/fmrl/diagnoser_0");
        let governance = ks.enclaves().join("governance.p7s");
        let text = std::fs::read_to_string(&governance).unwrap();
        let altered = text.replacen(
            "<allow_unauthenticated_participants>false",
            "<allow_unauthenticated_participants>true",
            1,
        );
        assert_ne!(text, altered);
        std::fs::write(&governance, altered).unwrap();
        let (path, problem) = refusal(&ks.enclave_dir("/fmrl/diagnoser_0"));
        assert!(path.ends_with("governance.p7s") && problem.contains("altered"), "{problem}");
    }

    #[test]
    fn a_missing_file_a_foreign_key_and_an_expired_certificate_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let ks = keystore(tmp.path(), "/fmrl/verifier_0");
        let dir = ks.enclave_dir("/fmrl/verifier_0");
        std::fs::remove_file(dir.join("permissions.p7s")).unwrap();
        let (path, problem) = refusal(&dir);
        assert!(path.ends_with("permissions.p7s") && problem.contains("missing"), "{problem}");
        ks.create_permission("/fmrl/verifier_0", None, Domains::One(0)).unwrap();
        check(&dir).unwrap();
        // A key of the same CA's other enclave does not belong to this certificate.
        ks.create_enclave("/fmrl/verifier_1", None, Domains::One(0)).unwrap();
        std::fs::copy(ks.enclave_dir("/fmrl/verifier_1").join("key.pem"), dir.join("key.pem"))
            .unwrap();
        let (path, problem) = refusal(&dir);
        assert!(path.ends_with("key.pem") && problem.contains("does not belong"), "{problem}");
        // An identity whose validity ended yesterday.
        let ca = openssl::x509::X509::from_pem(
            &std::fs::read(tmp.path().join("public/ca.cert.pem")).unwrap(),
        )
        .unwrap();
        let ca_key = openssl::pkey::PKey::private_key_from_pem(
            &std::fs::read(tmp.path().join("private/ca.key.pem")).unwrap(),
        )
        .unwrap();
        let expired = expired_certificate(&ca, &ca_key, "/fmrl/verifier_0");
        std::fs::write(dir.join("cert.pem"), expired.to_pem().unwrap()).unwrap();
        let (path, problem) = refusal(&dir);
        assert!(path.ends_with("cert.pem") && problem.contains("expired"), "{problem}");
    }

    fn expired_certificate(
        ca: &X509,
        ca_key: &openssl::pkey::PKey<openssl::pkey::Private>,
        enclave: &str,
    ) -> X509 {
        let key = openssl::pkey::PKey::from_ec_key(
            openssl::ec::EcKey::generate(
                &openssl::ec::EcGroup::from_curve_name(openssl::nid::Nid::X9_62_PRIME256V1)
                    .unwrap(),
            )
            .unwrap(),
        )
        .unwrap();
        let now =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs()
                as i64;
        let mut b = X509::builder().unwrap();
        b.set_version(2).unwrap();
        b.set_subject_name(&crate::security::keystore::name(enclave).unwrap()).unwrap();
        b.set_issuer_name(ca.subject_name()).unwrap();
        b.set_pubkey(&key).unwrap();
        b.set_not_before(&Asn1Time::from_unix(now - 10 * 86_400).unwrap()).unwrap();
        b.set_not_after(&Asn1Time::from_unix(now - 86_400).unwrap()).unwrap();
        b.sign(ca_key, openssl::hash::MessageDigest::sha256()).unwrap();
        b.build()
    }
}
