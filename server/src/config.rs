//! The coordinator's configuration: what `evolve-server start` flags and the TOML config file
//! set. Flags win over the file.
//!
//! ```toml
//! listen = "0.0.0.0:50051"
//! db = "/var/lib/evolve/evolve.db"
//! token_file = "/etc/evolve/token"      # or token = "..."
//! tls_cert = "server.pem"
//! tls_key = "server.key"
//! lease_seconds = 30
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
    #[error("the token is empty")]
    EmptyToken,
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
}

/// The TOML config file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    pub listen: Option<SocketAddr>,
    pub db: Option<PathBuf>,
    pub token: Option<String>,
    pub token_file: Option<PathBuf>,
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
    pub insecure: Option<bool>,
    pub lease_seconds: Option<u32>,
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

/// Everything [`crate::run`] needs besides the listener.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    pub db_path: PathBuf,
    /// Required `authorization: Bearer` token; `None` = open.
    pub token: Option<String>,
    pub tls: Option<TlsPem>,
    pub lease_seconds: u32,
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
    /// Defaults with the database at `db_path`.
    pub fn new(db_path: impl Into<PathBuf>) -> ServerConfig {
        ServerConfig {
            db_path: db_path.into(),
            token: None,
            tls: None,
            lease_seconds: DEFAULT_LEASE_SECONDS,
            reaper_interval: Duration::from_secs(1),
            progress_interval: Duration::from_secs(1),
            create_default_experiment: true,
            experiment: ExperimentConfig::default(),
            clock: Arc::new(SystemClock),
        }
    }

    /// Checks the settings that do not need the network or the disk.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.lease_seconds == 0 || self.lease_seconds > 86_400 {
            return Err(ConfigError::LeaseSeconds(self.lease_seconds));
        }
        if self.token.as_deref() == Some("") {
            return Err(ConfigError::EmptyToken);
        }
        Ok(())
    }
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

/// Reads a token file (trimmed of surrounding white space).
pub fn read_token_file(path: &Path) -> Result<String, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::TokenFile {
        path: path.display().to_string(),
        source,
    })?;
    let token = text.trim().to_owned();
    if token.is_empty() {
        return Err(ConfigError::EmptyTokenFile(path.display().to_string()));
    }
    Ok(token)
}

#[cfg(test)]
mod tests {
    use super::*;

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
    fn only_loopback_may_go_without_a_token() {
        let open: SocketAddr = "0.0.0.0:1".parse().unwrap();
        let local: SocketAddr = "127.0.0.1:1".parse().unwrap();
        assert!(check_exposure(open, None, false).is_err());
        assert!(check_exposure(open, Some("t"), false).is_ok());
        assert!(check_exposure(open, None, true).is_ok());
        assert!(check_exposure(local, None, false).is_ok());
    }
}
