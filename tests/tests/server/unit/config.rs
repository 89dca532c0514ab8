//! Unit tests of `evolve_server::config`.

use evolve_server::config::*;
use std::{net::SocketAddr, path::PathBuf};

#[test]
fn a_database_is_a_path_a_sqlite_url_or_a_postgres_url() {
    assert_eq!(
        Database::parse("runs/evolve.db"),
        Ok(Database::Sqlite(PathBuf::from("runs/evolve.db")))
    );
    assert_eq!(
        Database::parse("sqlite:///var/lib/evolve.db"),
        Ok(Database::Sqlite(PathBuf::from("/var/lib/evolve.db")))
    );
    for url in [
        "postgres://u@h/db",
        "postgresql://u:p@h:5433/db?sslmode=require",
    ] {
        assert_eq!(Database::parse(url), Ok(Database::Postgres(url.into())));
    }
    let refused = Database::parse("mysql://u@h/db").unwrap_err();
    assert!(
        refused.contains("unknown database scheme mysql://"),
        "{refused}"
    );
    assert!(Database::parse("").is_err());
    assert!(Database::parse("sqlite://").is_err());
    // In a config file too.
    let file: FileConfig = toml::from_str("db = \"postgres://u@h/db\"").unwrap();
    assert_eq!(
        file.db,
        Some(Database::Postgres("postgres://u@h/db".into()))
    );
    assert!(toml::from_str::<FileConfig>("db = \"mysql://u@h/db\"").is_err());
}

#[test]
fn a_postgres_password_is_never_shown() {
    let shown = Database::Postgres("postgres://evolve:hunter2@db.example:5432/evolve".into());
    assert_eq!(
        shown.to_string(),
        "postgres://evolve:***@db.example:5432/evolve"
    );
    let no_password = Database::Postgres("postgres://evolve@db.example/evolve".into());
    assert_eq!(
        no_password.to_string(),
        "postgres://evolve@db.example/evolve"
    );
}

#[test]
fn a_config_file_parses_and_mistakes_are_named() {
    let config: FileConfig = toml::from_str(
        "listen = \"0.0.0.0:6000\"\nlease_seconds = 5\n[experiment.wall_seek]\ngenerations = 3\n",
    )
    .unwrap();
    assert_eq!(config.lease_seconds, Some(5));
    assert_eq!(config.experiment.wall_seek.generations, Some(3));
    let error = toml::from_str::<FileConfig>("lease_secnds = 5\n")
        .unwrap_err()
        .to_string();
    assert!(error.contains("lease_secnds"), "{error}");
    let error = toml::from_str::<FileConfig>("[experiment.wall_seek]\npopulation = \"x\"\n")
        .unwrap_err()
        .to_string();
    assert!(error.contains("population"), "{error}");
}

#[test]
fn tokens_of_white_space_and_half_roles_are_refused() {
    let mut config = ServerConfig::new(PathBuf::from("x.db"));
    config.token = Some("   ".into());
    assert!(matches!(
        config.validate(),
        Err(ConfigError::UnprintableToken("token"))
    ));
    config.token = Some("two words".into());
    assert!(config.validate().is_err());
    config.token = Some("t0ken".into());
    assert!(config.validate().is_ok());
    config.token = None;
    config.admin_token = Some("admin".into());
    assert!(matches!(
        config.validate(),
        Err(ConfigError::HalfRoles {
            open: "worker service",
            ..
        })
    ));
    config.worker_token = Some("worker".into());
    assert!(config.validate().is_ok());
    assert_eq!(config.worker_role_token(), Some("worker"));
    assert_eq!(config.admin_role_token(), Some("admin"));
    config.admin_token = None;
    config.token = Some("both".into());
    assert_eq!(config.admin_role_token(), Some("both"));
    assert_eq!(config.worker_role_token(), Some("worker"));
}

#[test]
fn a_token_file_of_two_lines_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("token");
    std::fs::write(&path, "first\nsecond\n").unwrap();
    assert!(matches!(
        read_token_file(&path),
        Err(ConfigError::MultiLineTokenFile(_))
    ));
    std::fs::write(&path, "  only  \n").unwrap();
    assert_eq!(read_token_file(&path).unwrap(), "only");
}

#[test]
fn only_loopback_may_go_without_a_token() {
    let open: SocketAddr = "0.0.0.0:1".parse().unwrap();
    let local: SocketAddr = "127.0.0.1:1".parse().unwrap();
    assert!(check_exposure(open, None, false).is_err());
    assert!(check_exposure(open, Some("t"), false).is_ok());
    assert!(check_exposure(open, None, true).is_ok());
    assert!(check_exposure(local, None, false).is_ok());
}
