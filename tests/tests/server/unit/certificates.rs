//! Unit tests of `evolve_server::certificates`.

use std::os::unix::fs::PermissionsExt;
use std::{
    path::Path,
    time::{Duration, SystemTime},
};

use evolve_server::certificates::*;

fn request(out: &Path, names: &[&str]) -> TlsInit {
    TlsInit {
        names: names.iter().map(|n| (*n).to_owned()).collect(),
        out: out.to_owned(),
        days: 30,
        force: false,
    }
}

#[test]
fn writes_a_ca_a_certificate_and_an_owner_only_key() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tls");
    let written = init(
        &request(&out, &["Coordinator.Example", "10.0.0.5"]),
        SystemTime::UNIX_EPOCH + Duration::from_secs(1_735_689_600),
    )
    .unwrap();
    assert_eq!(
        written.names,
        [
            "coordinator.example",
            "10.0.0.5",
            "localhost",
            "127.0.0.1",
            "::1"
        ]
    );
    assert_eq!(written.valid_until, "2025-01-31");
    let mode = |path: &Path| std::fs::metadata(path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&written.key), 0o600);
    assert_eq!(mode(&written.cert), 0o644);
    let ca = std::fs::read_to_string(&written.ca).unwrap();
    let cert = std::fs::read_to_string(&written.cert).unwrap();
    let key = std::fs::read_to_string(&written.key).unwrap();
    assert!(ca.starts_with("-----BEGIN CERTIFICATE-----"), "{ca}");
    assert!(cert.starts_with("-----BEGIN CERTIFICATE-----"), "{cert}");
    assert!(key.starts_with("-----BEGIN PRIVATE KEY-----"));
    assert_ne!(ca, cert);
}

#[test]
fn existing_files_are_kept_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let now = SystemTime::now();
    let first = init(&request(dir.path(), &[]), now).unwrap();
    let ca = std::fs::read(&first.ca).unwrap();
    std::fs::set_permissions(&first.key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let refused = init(&request(dir.path(), &["other.example"]), now).unwrap_err();
    assert!(matches!(&refused, CertificateError::Exists(paths) if paths.len() == 3));
    assert!(refused.to_string().contains("--force"), "{refused}");
    assert_eq!(
        std::fs::read(&first.ca).unwrap(),
        ca,
        "nothing was replaced"
    );

    let forced = TlsInit {
        force: true,
        ..request(dir.path(), &["other.example"])
    };
    let second = init(&forced, now).unwrap();
    assert_ne!(std::fs::read(&second.ca).unwrap(), ca);
    let mode = std::fs::metadata(&second.key).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "a replaced key is owner-only again");
}

#[test]
fn names_a_client_cannot_use_are_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["has space", "http://host", "a..b"] {
        let error = init(&request(dir.path(), &[name]), SystemTime::now()).unwrap_err();
        assert!(
            matches!(&error, CertificateError::BadName { name: bad } if bad == name),
            "{name}: {error}"
        );
    }
    let no_days = TlsInit {
        days: 0,
        ..request(dir.path(), &[])
    };
    assert!(matches!(
        init(&no_days, SystemTime::now()),
        Err(CertificateError::NoDays)
    ));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
