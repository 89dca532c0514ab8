//! The coordinator's TLS files, made in-process (`evolve-server tls init`): a private CA
//! certificate (`ca.pem`, what workers and clients trust with `--tls-ca`) and a server
//! certificate signed by it with its key (`server.pem`, `server.key`, what `start --tls-cert
//! --tls-key` serves). This module writes files; it does not serve them (that is `config::TlsPem`
//! and `run`).
//!
//! [choice] The certificate is for the names given plus `localhost`, `127.0.0.1` and `::1`, so
//! a client on the coordinator's own machine can always reach it by loopback. A name that parses
//! as an IP address is an IP address name, any other a DNS name. The CA's private key is not
//! kept: it signs the server's certificate and is dropped, so no other certificate can ever be
//! signed by this CA, and there is no CA key to protect. To change the names or renew, make the
//! three files again (`--force`) and copy the new `ca.pem` to the clients. The CA may sign end
//! entities only (path length 0); both certificates are valid from an hour before they are made
//! (clock skew) for the given number of days.

use std::{
    fs::OpenOptions,
    io::Write,
    net::IpAddr,
    path::{Path, PathBuf},
    time::{Duration, SystemTime},
};

use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose, SanType,
};
use rustls_pki_types::ServerName;
use thiserror::Error;

/// The names every server certificate carries besides the ones asked for.
pub const LOOPBACK_NAMES: [&str; 3] = ["localhost", "127.0.0.1", "::1"];

/// Days the certificates are valid by default.
pub const DEFAULT_DAYS: u32 = 365;

/// File names of what [`init`] writes.
pub const CA_FILE: &str = "ca.pem";
pub const CERT_FILE: &str = "server.pem";
pub const KEY_FILE: &str = "server.key";

/// How long before the moment they are made the certificates become valid (other machines'
/// clocks may lag).
const CLOCK_SKEW: Duration = Duration::from_secs(3600);

/// What to make.
#[derive(Clone, Debug)]
pub struct TlsInit {
    /// The names clients will use for the server (host names or IP addresses).
    pub names: Vec<String>,
    /// The folder to write into (created if missing).
    pub out: PathBuf,
    /// Days the certificates are valid.
    pub days: u32,
    /// Replace files that exist.
    pub force: bool,
}

/// What [`init`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlsFilesWritten {
    /// The CA certificate for the clients' `--tls-ca`.
    pub ca: PathBuf,
    /// The server's certificate for `--tls-cert`.
    pub cert: PathBuf,
    /// The server's private key for `--tls-key` (owner-only permissions).
    pub key: PathBuf,
    /// Every name the server's certificate is valid for.
    pub names: Vec<String>,
    /// The day (UTC) the certificates expire, `YYYY-MM-DD`.
    pub valid_until: String,
}

/// Why the TLS files were not made.
#[derive(Debug, Error)]
pub enum CertificateError {
    #[error("{name:?} is not a host name or an IP address a client could connect to")]
    BadName { name: String },
    #[error("--days must be at least 1")]
    NoDays,
    #[error("{} already exist(s); pass --force to replace", list(.0))]
    Exists(Vec<PathBuf>),
    #[error("cannot create {path}: {source}")]
    CreateDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot make the certificates: {0}")]
    Generate(#[from] rcgen::Error),
}

fn list(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|path| path.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Makes a CA and a server certificate it signs for `request.names` (and the loopback names),
/// valid from shortly before `now`, and writes `ca.pem`, `server.pem` and `server.key` (mode
/// 0600) into `request.out`. Nothing is written if any of them exists and `force` is not set, or
/// if a name is not one a client could connect to.
pub fn init(request: &TlsInit, now: SystemTime) -> Result<TlsFilesWritten, CertificateError> {
    if request.days == 0 {
        return Err(CertificateError::NoDays);
    }
    let names = server_names(&request.names)?;
    let paths = [CA_FILE, CERT_FILE, KEY_FILE].map(|file| request.out.join(file));
    let existing: Vec<PathBuf> = paths.iter().filter(|p| p.exists()).cloned().collect();
    if !request.force && !existing.is_empty() {
        return Err(CertificateError::Exists(existing));
    }

    let not_before = now - CLOCK_SKEW;
    let not_after = now + Duration::from_secs(u64::from(request.days) * 86_400);
    let subject = |common_name: String| {
        let mut name = DistinguishedName::new();
        name.push(DnType::OrganizationName, "evolve");
        name.push(DnType::CommonName, common_name);
        name
    };

    let mut ca_params = CertificateParams::default();
    ca_params.distinguished_name = subject(format!("evolve CA for {}", names[0].0));
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca_params.key_usages = vec![
        KeyUsagePurpose::KeyCertSign,
        KeyUsagePurpose::CrlSign,
        KeyUsagePurpose::DigitalSignature,
    ];
    ca_params.not_before = not_before.into();
    ca_params.not_after = not_after.into();
    let ca_key = KeyPair::generate()?;
    let ca_cert = ca_params.self_signed(&ca_key)?;
    let ca = Issuer::new(ca_params, ca_key);

    let mut server_params = CertificateParams::default();
    server_params.distinguished_name = subject(format!("evolve coordinator {}", names[0].0));
    server_params.subject_alt_names = names.iter().map(|(_, san)| san.clone()).collect();
    server_params.is_ca = IsCa::ExplicitNoCa;
    server_params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    server_params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth];
    server_params.use_authority_key_identifier_extension = true;
    server_params.not_before = not_before.into();
    server_params.not_after = not_after.into();
    let server_key = KeyPair::generate()?;
    let server_cert = server_params.signed_by(&server_key, &ca)?;
    let valid_until = server_params.not_after.date().to_string();

    std::fs::create_dir_all(&request.out).map_err(|source| CertificateError::CreateDir {
        path: request.out.clone(),
        source,
    })?;
    let [ca_path, cert_path, key_path] = paths;
    write_file(&ca_path, ca_cert.pem().as_bytes(), 0o644)?;
    write_file(&cert_path, server_cert.pem().as_bytes(), 0o644)?;
    write_file(&key_path, server_key.serialize_pem().as_bytes(), 0o600)?;
    Ok(TlsFilesWritten {
        ca: ca_path,
        cert: cert_path,
        key: key_path,
        names: names.into_iter().map(|(name, _)| name).collect(),
        valid_until,
    })
}

/// The names asked for, then the loopback ones, without repeats, each as a subject alternative
/// name: an IP address name when it parses as one, a DNS name otherwise.
fn server_names(asked: &[String]) -> Result<Vec<(String, SanType)>, CertificateError> {
    let mut names: Vec<(String, SanType)> = Vec::new();
    let asked = asked
        .iter()
        .map(|name| name.trim())
        .filter(|n| !n.is_empty());
    for name in asked.chain(LOOPBACK_NAMES) {
        let bad = || CertificateError::BadName {
            name: name.to_owned(),
        };
        let san = match name.trim_matches(['[', ']']).parse::<IpAddr>() {
            Ok(address) => SanType::IpAddress(address),
            // The same rule a client applies to the URL's host or --tls-domain.
            Err(_) => match ServerName::try_from(name) {
                Ok(ServerName::DnsName(_)) => {
                    SanType::DnsName(name.to_ascii_lowercase().try_into().map_err(|_| bad())?)
                }
                _ => return Err(bad()),
            },
        };
        if !names.iter().any(|(_, known)| *known == san) {
            let shown = match &san {
                SanType::IpAddress(address) => address.to_string(),
                _ => name.to_ascii_lowercase(),
            };
            names.push((shown, san));
        }
    }
    Ok(names)
}

/// Writes `contents` to `path` with permissions `mode` (also when the file existed before).
fn write_file(path: &Path, contents: &[u8], mode: u32) -> Result<(), CertificateError> {
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let error = |source| CertificateError::Write {
        path: path.to_owned(),
        source,
    };
    let mut file = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(mode)
        .open(path)
        .map_err(error)?;
    // A file that existed keeps its old permissions on open: set them before writing.
    file.set_permissions(std::fs::Permissions::from_mode(mode))
        .map_err(error)?;
    file.write_all(contents).map_err(error)?;
    file.sync_all().map_err(error)
}
