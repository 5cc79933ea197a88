//! An SROS2 keystore, written as `ros2 security` writes it, so either tool can read the
//! other's:
//!
//! ```text
//! DIR/public/ca.cert.pem                 one CA (prime256v1, SHA-256) for both roles;
//! DIR/public/{identity,permissions}_ca.cert.pem -> ca.cert.pem
//! DIR/private/ca.key.pem                 its key (PKCS#8, unencrypted, mode 0600)
//! DIR/private/{identity,permissions}_ca.key.pem -> ca.key.pem
//! DIR/enclaves/governance.{xml,p7s}      the domain's rules, S/MIME-signed by the CA
//! DIR/enclaves/<enclave>/cert.pem, key.pem         the enclave's identity (CN=<enclave>)
//! DIR/enclaves/<enclave>/permissions.{xml,p7s}     its grant, signed
//! DIR/enclaves/<enclave>/{identity_ca.cert.pem,permissions_ca.cert.pem,governance.p7s}
//!                                        relative links to the shared files
//! ```
//!
//! Certificates, keys and signatures are OpenSSL's (the library RustDDS links); nothing here
//! is hand-written crypto.

use super::documents::{self, Domains, Grant};
use super::SecurityError;
use openssl::asn1::Asn1Time;
use openssl::bn::{BigNum, MsbOption};
use openssl::ec::{EcGroup, EcKey};
use openssl::hash::MessageDigest;
use openssl::nid::Nid;
use openssl::pkcs7::{Pkcs7, Pkcs7Flags};
use openssl::pkey::{PKey, Private};
use openssl::stack::Stack;
use openssl::x509::extension::BasicConstraints;
use openssl::x509::{X509Name, X509NameBuilder, X509};
use std::path::{Path, PathBuf};

/// The common name of a keystore's CA (the same as `ros2 security`'s).
pub const CA_COMMON_NAME: &str = "sros2CA";
/// How long certificates are valid, in days (as `ros2 security` makes them).
pub const VALID_DAYS: u32 = 3650;

/// The file names of an enclave directory, as rmw_dds_common and RustDDS expect them.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// A keystore's folders.
#[derive(Clone, Debug)]
pub struct Keystore {
    root: PathBuf,
}

impl Keystore {
    /// The keystore at `root` (not read until used).
    pub fn at(root: impl Into<PathBuf>) -> Keystore {
        Keystore { root: root.into() }
    }

    /// Its root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn public(&self, file: &str) -> PathBuf {
        self.root.join("public").join(file)
    }

    fn private(&self, file: &str) -> PathBuf {
        self.root.join("private").join(file)
    }

    /// The folder of enclaves.
    pub fn enclaves(&self) -> PathBuf {
        self.root.join("enclaves")
    }

    /// The folder of enclave `enclave` (`/fmrl/learner` is `enclaves/fmrl/learner`).
    pub fn enclave_dir(&self, enclave: &str) -> PathBuf {
        let mut dir = self.enclaves();
        for part in enclave.split('/').filter(|p| !p.is_empty()) {
            dir.push(part);
        }
        dir
    }

    /// Whether it holds what `ros2 security` checks for: both CAs' certificates and keys and
    /// the signed governance.
    pub fn is_valid(&self) -> bool {
        self.public("identity_ca.cert.pem").is_file()
            && self.public("permissions_ca.cert.pem").is_file()
            && self.private("identity_ca.key.pem").is_file()
            && self.private("permissions_ca.key.pem").is_file()
            && self.enclaves().join("governance.p7s").is_file()
    }

    /// Whether it holds both CAs' private keys, so it can issue identities and sign
    /// permissions (a machine given only its enclaves and `public/` cannot).
    pub fn can_sign(&self) -> bool {
        self.is_valid()
    }

    /// Whether any part of a keystore is already there.
    pub fn exists(&self) -> bool {
        ["public", "private", "enclaves"].iter().any(|d| self.root.join(d).exists())
    }

    /// Creates the keystore: its CA and the signed governance for `domains`. Refuses a
    /// folder that already holds any part of a keystore (its CA would be lost).
    pub fn create(&self, domains: Domains) -> Result<(), SecurityError> {
        if self.exists() {
            return Err(SecurityError::KeystoreExists(self.root.clone()));
        }
        for dir in [self.root.join("public"), self.root.join("private"), self.enclaves()] {
            mkdir(&dir)?;
        }
        let (cert, key) = certificate(&name(CA_COMMON_NAME)?, None, true)?;
        write(&self.public("ca.cert.pem"), &cert.to_pem()?)?;
        write_secret(&self.private("ca.key.pem"), &key.private_key_to_pem_pkcs8()?)?;
        for role in ["identity_ca", "permissions_ca"] {
            link(Path::new("ca.cert.pem"), &self.public(&format!("{role}.cert.pem")))?;
            link(Path::new("ca.key.pem"), &self.private(&format!("{role}.key.pem")))?;
        }
        let governance = documents::governance_xml(domains);
        let gov = self.enclaves();
        write(&gov.join("governance.xml"), governance.as_bytes())?;
        write(&gov.join("governance.p7s"), &sign(&cert, &key, governance.as_bytes())?)?;
        Ok(())
    }

    fn load_ca(&self, role: &str) -> Result<(X509, PKey<Private>), SecurityError> {
        if !self.is_valid() {
            return Err(SecurityError::NoKeystore(self.root.clone()));
        }
        let cert_path = self.public(&format!("{role}.cert.pem"));
        let key_path = self.private(&format!("{role}.key.pem"));
        let cert = X509::from_pem(&read(&cert_path)?)
            .map_err(|e| SecurityError::file(&cert_path, format!("not a PEM certificate: {e}")))?;
        let key = PKey::private_key_from_pem(&read(&key_path)?)
            .map_err(|e| SecurityError::file(&key_path, format!("not a PEM private key: {e}")))?;
        Ok((cert, key))
    }

    /// Creates enclave `enclave`: its identity (kept if it exists, as `ros2 security` does),
    /// the links to the shared files, and its least-privilege permissions for a node of
    /// `kind` (by default the kind its name says).
    pub fn create_enclave(
        &self,
        enclave: &str,
        kind: Option<&str>,
        domains: Domains,
    ) -> Result<Grant, SecurityError> {
        let grant = documents::grant(enclave, kind)?;
        let (ca_cert, ca_key) = self.load_ca("identity_ca")?;
        let dir = self.enclave_dir(enclave);
        mkdir(&dir)?;
        let up =
            PathBuf::from_iter(dir.strip_prefix(&self.root).unwrap_or(&dir).iter().map(|_| ".."));
        for shared in ["identity_ca.cert.pem", "permissions_ca.cert.pem"] {
            link(&up.join("public").join(shared), &dir.join(shared))?;
        }
        link(&up.join("enclaves").join("governance.p7s"), &dir.join("governance.p7s"))?;
        if !dir.join("cert.pem").is_file() || !dir.join("key.pem").is_file() {
            let (cert, key) = certificate(&name(enclave)?, Some((&ca_cert, &ca_key)), false)?;
            write_secret(&dir.join("key.pem"), &key.private_key_to_pem_pkcs8()?)?;
            write(&dir.join("cert.pem"), &cert.to_pem()?)?;
        }
        self.write_permission(&grant, domains)?;
        Ok(grant)
    }

    /// (Re)writes the permissions of enclave `enclave` for a node of `kind`, valid as long
    /// as its certificate, and signs them.
    pub fn create_permission(
        &self,
        enclave: &str,
        kind: Option<&str>,
        domains: Domains,
    ) -> Result<Grant, SecurityError> {
        let grant = documents::grant(enclave, kind)?;
        self.write_permission(&grant, domains)?;
        Ok(grant)
    }

    fn write_permission(&self, grant: &Grant, domains: Domains) -> Result<(), SecurityError> {
        let (ca_cert, ca_key) = self.load_ca("permissions_ca")?;
        let dir = self.enclave_dir(&grant.enclave);
        let cert_path = dir.join("cert.pem");
        if !cert_path.is_file() {
            return Err(SecurityError::NoEnclave { enclave: grant.enclave.clone(), dir });
        }
        let cert = X509::from_pem(&read(&cert_path)?)
            .map_err(|e| SecurityError::file(&cert_path, format!("not a PEM certificate: {e}")))?;
        let xml = documents::permissions_xml(
            grant,
            domains,
            &iso_time(cert.not_before())?,
            &iso_time(cert.not_after())?,
        );
        write(&dir.join("permissions.xml"), xml.as_bytes())?;
        write(&dir.join("permissions.p7s"), &sign(&ca_cert, &ca_key, xml.as_bytes())?)?;
        Ok(())
    }
}

/// `CN=<common_name>`.
pub fn name(common_name: &str) -> Result<X509Name, SecurityError> {
    let mut b = X509NameBuilder::new()?;
    b.append_entry_by_nid(Nid::COMMONNAME, common_name)?;
    Ok(b.build())
}

/// A new prime256v1 key and its certificate for `subject`, signed by `issuer` (self-signed
/// when None), valid from a day ago (as `ros2 security` does, for peers whose clock is
/// behind) for [`VALID_DAYS`].
pub fn certificate(
    subject: &X509Name,
    issuer: Option<(&X509, &PKey<Private>)>,
    ca: bool,
) -> Result<(X509, PKey<Private>), SecurityError> {
    let group = EcGroup::from_curve_name(Nid::X9_62_PRIME256V1)?;
    let key = PKey::from_ec_key(EcKey::generate(&group)?)?;
    let mut serial = BigNum::new()?;
    serial.rand(159, MsbOption::MAYBE_ZERO, false)?;
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    let serial = serial.to_asn1_integer()?;
    let not_before = Asn1Time::from_unix(now - 86_400)?;
    let not_after = Asn1Time::days_from_now(VALID_DAYS)?;
    let mut b = X509::builder()?;
    b.set_version(2)?;
    b.set_serial_number(&serial)?;
    b.set_subject_name(subject)?;
    b.set_issuer_name(issuer.map_or(subject, |(c, _)| c.subject_name()))?;
    b.set_pubkey(&key)?;
    b.set_not_before(&not_before)?;
    b.set_not_after(&not_after)?;
    let constraints = if ca {
        BasicConstraints::new().critical().ca().pathlen(1).build()?
    } else {
        BasicConstraints::new().build()?
    };
    b.append_extension(constraints)?;
    b.sign(issuer.map_or(&key, |(_, k)| k), MessageDigest::sha256())?;
    Ok((b.build(), key))
}

/// `content` clear-signed as S/MIME (detached, text), as `ros2 security` and
/// `openssl smime -sign -text` sign governance and permissions.
pub fn sign(cert: &X509, key: &PKey<Private>, content: &[u8]) -> Result<Vec<u8>, SecurityError> {
    let flags = Pkcs7Flags::DETACHED | Pkcs7Flags::TEXT;
    let no_extra_certs = Stack::new()?;
    let signed = Pkcs7::sign(cert, key, &no_extra_certs, content, flags)?;
    Ok(signed.to_smime(content, flags)?)
}

/// A certificate time as the permissions document writes it (`YYYY-MM-DDThh:mm:ss`, UTC).
pub fn iso_time(t: &openssl::asn1::Asn1TimeRef) -> Result<String, SecurityError> {
    let epoch = Asn1Time::from_unix(0)?;
    let d = epoch.diff(t)?;
    let secs = i64::from(d.days) * 86_400 + i64::from(d.secs);
    Ok(civil(secs))
}

/// Unix seconds as `YYYY-MM-DDThh:mm:ss` (UTC).
fn civil(secs: i64) -> String {
    let t = crate::civil::utc(secs);
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}",
        t.year, t.month, t.day, t.hour, t.minute, t.second
    )
}

fn mkdir(dir: &Path) -> Result<(), SecurityError> {
    std::fs::create_dir_all(dir).map_err(|e| SecurityError::io(dir, e))
}

fn read(path: &Path) -> Result<Vec<u8>, SecurityError> {
    std::fs::read(path).map_err(|e| SecurityError::io(path, e))
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), SecurityError> {
    std::fs::write(path, bytes).map_err(|e| SecurityError::io(path, e))
}

/// Writes a private key readable by its owner only.
fn write_secret(path: &Path, bytes: &[u8]) -> Result<(), SecurityError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .map_err(|e| SecurityError::io(path, e))?;
    f.write_all(bytes).map_err(|e| SecurityError::io(path, e))
}

/// A relative symbolic link `dst -> src`, replaced if it points elsewhere.
fn link(src: &Path, dst: &Path) -> Result<(), SecurityError> {
    if let Ok(existing) = std::fs::read_link(dst) {
        if existing == src {
            return Ok(());
        }
    }
    if dst.symlink_metadata().is_ok() {
        std::fs::remove_file(dst).map_err(|e| SecurityError::io(dst, e))?;
    }
    std::os::unix::fs::symlink(src, dst).map_err(|e| SecurityError::io(dst, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_certificate_time_round_trips_through_iso() {
        let t = Asn1Time::from_unix(1_798_761_599).unwrap();
        assert_eq!(iso_time(&t).unwrap(), "2026-12-31T23:59:59");
    }
}
