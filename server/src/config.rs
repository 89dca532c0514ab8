//! The coordinator's configuration: what `evolve-server start` flags and the TOML config file
//! set. Flags win over the file.
//!
//! ```toml
//! listen = "0.0.0.0:50051"
//! db = "/var/lib/evolve/evolve.db"      # or "postgres://evolve@db.example/evolve"
//! token_file = "/etc/evolve/token"      # or token = "..."; serves both roles
//! # worker_token_file = "/etc/evolve/worker-token"  # the worker service only
//! # admin_token_file = "/etc/evolve/admin-token"    # the user service only
//! tls_cert = "server.pem"
//! tls_key = "server.key"
//! lease_seconds = 30
//! max_connections = 1024                 # the connection limits (connections.rs); these are
//! idle_timeout_seconds = 60.0            # the defaults
//! keepalive_interval_seconds = 20.0
//! keepalive_timeout_seconds = 20.0
//! max_streams_per_connection = 100
//! max_health_watches = 64
//!
//! [experiment.wall_seek]                 # the default experiment's runs; unset = defaults
//! generations = 23
//! [experiment.salience]
//! population = 40
//! ```

use std::{
    net::SocketAddr,
    path::{Path, PathBuf},
    sync::Arc,
    time::Duration,
};

use serde::Deserialize;
use thiserror::Error;

use crate::{
    clock::{Clock, SystemClock},
    connections::{ConnectionLimits, LimitError},
    experiment::ExperimentConfig,
};

/// Default listening address.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:50051";
/// Default database file.
pub const DEFAULT_DB: &str = "evolve.db";
/// Default lease length.
pub const DEFAULT_LEASE_SECONDS: u32 = 30;
/// Largest request the services decode; bigger ones get RESOURCE_EXHAUSTED.
pub const MAX_MESSAGE_BYTES: usize = 4 * 1024 * 1024;

/// Why a configuration cannot be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("config file {path} is not valid: {message}")]
    Parse { path: String, message: String },
    #[error("cannot read token file {path}: {source}")]
    TokenFile {
        path: String,
        source: std::io::Error,
    },
    #[error("token file {0} is empty")]
    EmptyTokenFile(String),
    #[error("token file {0} holds more than one line; a token is one line")]
    MultiLineTokenFile(String),
    #[error("the {0} is empty")]
    EmptyToken(&'static str),
    #[error("the {0} holds white space or control characters; a token is visible characters only")]
    UnprintableToken(&'static str),
    #[error(
        "a {given} without a {missing} or --token would leave the {open} open to anyone; give \
         both, or --token for both"
    )]
    HalfRoles {
        given: &'static str,
        missing: &'static str,
        open: &'static str,
    },
    #[error("cannot read TLS {what} {path}: {source}")]
    Tls {
        what: &'static str,
        path: String,
        source: std::io::Error,
    },
    #[error("--tls-cert and --tls-key go together")]
    TlsHalf,
    #[error(
        "refusing to listen on non-loopback address {0} without a token; give --token, \
             --token-file or EVOLVE_TOKEN, or --insecure to allow anyone who can reach it"
    )]
    OpenToTheNetwork(SocketAddr),
    #[error("lease_seconds must be in 1..=86400, got {0}")]
    LeaseSeconds(u32),
    #[error(transparent)]
    Connections(#[from] LimitError),
}

/// The TOML config file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    pub listen: Option<SocketAddr>,
    pub db: Option<Database>,
    pub token: Option<String>,
    pub token_file: Option<PathBuf>,
    pub worker_token: Option<String>,
    pub worker_token_file: Option<PathBuf>,
    pub admin_token: Option<String>,
    pub admin_token_file: Option<PathBuf>,
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
    pub insecure: Option<bool>,
    pub lease_seconds: Option<u32>,
    pub max_connections: Option<usize>,
    pub idle_timeout_seconds: Option<f64>,
    pub keepalive_interval_seconds: Option<f64>,
    pub keepalive_timeout_seconds: Option<f64>,
    pub max_streams_per_connection: Option<u32>,
    pub max_health_watches: Option<usize>,
    #[serde(default)]
    pub experiment: ExperimentConfig,
}

impl FileConfig {
    /// Reads and parses a config file; errors name the file and the line.
    pub fn load(path: &Path) -> Result<FileConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }
}

/// PEM certificate chain and key.
#[derive(Clone, Debug)]
pub struct TlsPem {
    pub cert: Vec<u8>,
    pub key: Vec<u8>,
}

impl TlsPem {
    /// Reads the two PEM files.
    pub fn read(cert: &Path, key: &Path) -> Result<TlsPem, ConfigError> {
        let read = |what, path: &Path| {
            std::fs::read(path).map_err(|source| ConfigError::Tls {
                what,
                path: path.display().to_string(),
                source,
            })
        };
        Ok(TlsPem {
            cert: read("certificate", cert)?,
            key: read("key", key)?,
        })
    }
}

/// Where the coordinator's state lives [choice: SQLite by default, a file beside the server,
/// nothing to install; PostgreSQL when the state should live apart from the coordinator's
/// machine]. Written as a path or `sqlite://PATH` for a SQLite file, `postgres://…` or
/// `postgresql://…` for a PostgreSQL database (the URL as libpq reads it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Database {
    Sqlite(PathBuf),
    Postgres(String),
}

impl Database {
    /// The database a `--db` value or a config file's `db` names.
    pub fn parse(text: &str) -> Result<Database, String> {
        if text.is_empty() {
            return Err("the database is empty: give a file path or a postgres:// URL".into());
        }
        if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            return Ok(Database::Postgres(text.to_owned()));
        }
        if let Some(path) = text.strip_prefix("sqlite://") {
            if path.is_empty() {
                return Err("sqlite:// names no file".into());
            }
            return Ok(Database::Sqlite(PathBuf::from(path)));
        }
        if let Some((scheme, _)) = text.split_once("://") {
            return Err(format!(
                "unknown database scheme {scheme}://: give a file path, sqlite://PATH or \
                 postgres://URL"
            ));
        }
        Ok(Database::Sqlite(PathBuf::from(text)))
    }

    /// The SQLite file, if that is the engine.
    pub fn sqlite_path(&self) -> Option<&Path> {
        match self {
            Database::Sqlite(path) => Some(path),
            Database::Postgres(_) => None,
        }
    }
}

impl std::str::FromStr for Database {
    type Err = String;
    fn from_str(text: &str) -> Result<Database, String> {
        Database::parse(text)
    }
}

impl<'de> Deserialize<'de> for Database {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Database, D::Error> {
        let text = String::deserialize(deserializer)?;
        Database::parse(&text).map_err(serde::de::Error::custom)
    }
}

/// Shown in logs: a SQLite path, or a PostgreSQL URL without its password.
impl std::fmt::Display for Database {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Database::Sqlite(path) => write!(f, "{}", path.display()),
            Database::Postgres(url) => {
                let Some((scheme, rest)) = url.split_once("://") else {
                    return write!(f, "{url}");
                };
                match rest.split_once('@') {
                    Some((credentials, host)) if credentials.contains(':') => {
                        let user = credentials.split(':').next().unwrap_or_default();
                        write!(f, "{scheme}://{user}:***@{host}")
                    }
                    _ => write!(f, "{url}"),
                }
            }
        }
    }
}

impl From<PathBuf> for Database {
    fn from(path: PathBuf) -> Database {
        Database::Sqlite(path)
    }
}

impl From<&PathBuf> for Database {
    fn from(path: &PathBuf) -> Database {
        Database::Sqlite(path.clone())
    }
}

impl From<&Path> for Database {
    fn from(path: &Path) -> Database {
        Database::Sqlite(path.to_owned())
    }
}

/// Everything [`crate::run`] needs besides the listener.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    pub db: Database,
    /// Required `authorization: Bearer` token of both services (unless a role's own is set);
    /// `None` and no role token = open.
    pub token: Option<String>,
    /// The worker service's token instead of `token`: it can make worker calls only.
    pub worker_token: Option<String>,
    /// The user service's token instead of `token`: it cannot make worker calls.
    pub admin_token: Option<String>,
    pub tls: Option<TlsPem>,
    pub lease_seconds: u32,
    /// How many connections, for how long, with how many calls each (`connections.rs`).
    pub connections: ConnectionLimits,
    /// How often the reaper looks for expired leases.
    pub reaper_interval: Duration,
    /// How often the progress feed sends job progress (when something changed).
    pub progress_interval: Duration,
    /// Create the default experiment on an empty database.
    pub create_default_experiment: bool,
    pub experiment: ExperimentConfig,
    pub clock: Arc<dyn Clock>,
}

impl ServerConfig {
    /// Defaults with the database `db` (a SQLite file's path, or a [`Database`]).
    pub fn new(db: impl Into<Database>) -> ServerConfig {
        ServerConfig {
            db: db.into(),
            token: None,
            worker_token: None,
            admin_token: None,
            tls: None,
            lease_seconds: DEFAULT_LEASE_SECONDS,
            connections: ConnectionLimits::default(),
            reaper_interval: Duration::from_secs(1),
            progress_interval: Duration::from_secs(1),
            create_default_experiment: true,
            experiment: ExperimentConfig::default(),
            clock: Arc::new(SystemClock::new()),
        }
    }

    /// Checks the settings that do not need the network or the disk.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.lease_seconds == 0 || self.lease_seconds > 86_400 {
            return Err(ConfigError::LeaseSeconds(self.lease_seconds));
        }
        self.connections.validate()?;
        for (what, token) in [
            ("token", &self.token),
            ("worker token", &self.worker_token),
            ("admin token", &self.admin_token),
        ] {
            if let Some(token) = token {
                check_token(what, token)?;
            }
        }
        match (self.worker_role_token(), self.admin_role_token()) {
            (Some(_), None) => Err(ConfigError::HalfRoles {
                given: "worker token",
                missing: "admin token",
                open: "user service",
            }),
            (None, Some(_)) => Err(ConfigError::HalfRoles {
                given: "admin token",
                missing: "worker token",
                open: "worker service",
            }),
            _ => Ok(()),
        }
    }

    /// The token the worker service requires (`None`: open).
    pub fn worker_role_token(&self) -> Option<&str> {
        self.worker_token.as_deref().or(self.token.as_deref())
    }

    /// The token the user service requires (`None`: open).
    pub fn admin_role_token(&self) -> Option<&str> {
        self.admin_token.as_deref().or(self.token.as_deref())
    }
}

/// A token is one run of visible characters: not empty, no white space, no control character
/// (which a header could not carry, or a copy and paste would lose).
pub fn check_token(what: &'static str, token: &str) -> Result<(), ConfigError> {
    if token.is_empty() {
        return Err(ConfigError::EmptyToken(what));
    }
    if token.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(ConfigError::UnprintableToken(what));
    }
    Ok(())
}

/// Refuses a non-loopback address without a token, unless `insecure`.
pub fn check_exposure(
    addr: SocketAddr,
    token: Option<&str>,
    insecure: bool,
) -> Result<(), ConfigError> {
    if token.is_none() && !insecure && !addr.ip().is_loopback() {
        return Err(ConfigError::OpenToTheNetwork(addr));
    }
    Ok(())
}

/// Reads a token file: one line (trimmed of surrounding white space). Warns when the file can be
/// read by its group or by everyone.
pub fn read_token_file(path: &Path) -> Result<String, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::TokenFile {
        path: path.display().to_string(),
        source,
    })?;
    let token = text.trim().to_owned();
    if token.is_empty() {
        return Err(ConfigError::EmptyTokenFile(path.display().to_string()));
    }
    if token.contains(['\n', '\r']) {
        return Err(ConfigError::MultiLineTokenFile(path.display().to_string()));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        if let Ok(metadata) = std::fs::metadata(path)
            && metadata.permissions().mode() & 0o077 != 0
        {
            tracing::warn!(
                "token file {} can be read by others than its owner (mode {:o}); \
                 chmod 600 it",
                path.display(),
                metadata.permissions().mode() & 0o777
            );
        }
    }
    Ok(token)
}
