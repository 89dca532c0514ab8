//! Connecting to the coordinator: the server address, the bearer token and TLS trust, as flags,
//! environment variables or values, turned into a tonic [`Channel`] and typed, authenticated
//! clients. Shared by the worker and the CLI. This module opens connections; it does not retry
//! them (the callers decide how long to wait).
//!
//! Conventions (the team's shared contract):
//! - address: `--server URL`, env `EVOLVE_SERVER`, default `http://127.0.0.1:50051`;
//! - token: `--token`, env `EVOLVE_TOKEN`, or `--token-file PATH`; sent on every call as the
//!   metadata `authorization: Bearer <token>`;
//! - TLS: an `https://` URL uses TLS and needs `--tls-ca PEM` (the CA the server's certificate is
//!   signed by; no system roots are built in) and optionally `--tls-domain NAME` (default: the
//!   URL's host).
//!
//! A connection that fails for a reason the user can fix (a scheme the server does not speak, a
//! certificate the client cannot trust) fails with that reason in words ([`diagnose`]).

use std::{path::PathBuf, time::Duration};

use proto::v1::{
    user_service_client::UserServiceClient, worker_service_client::WorkerServiceClient,
};
use thiserror::Error;
use tonic::{
    Request, Status,
    metadata::{Ascii, MetadataValue},
    service::{Interceptor, interceptor::InterceptedService},
    transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Uri},
};

use crate::diagnose::{self, ConnectionProblem};

/// The default coordinator address.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

/// How a PEM certificate begins (a CA file without one trusts nothing).
const CERTIFICATE_PEM_LABEL: &[u8] = b"-----BEGIN CERTIFICATE-----";

/// Largest gRPC message a client decodes (a run history with every genome can be large).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// A worker-service client that sends the bearer token on every call.
pub type WorkerClient = WorkerServiceClient<InterceptedService<Channel, AuthInterceptor>>;
/// A user-service client that sends the bearer token on every call.
pub type UserClient = UserServiceClient<InterceptedService<Channel, AuthInterceptor>>;

/// Why a connection could not be configured or opened.
#[derive(Debug, Error)]
pub enum ConnectError {
    #[error("invalid server URL {url:?}: {reason}")]
    InvalidUrl { url: String, reason: String },
    #[error("server URL {0:?} must start with http:// or https://")]
    UnsupportedScheme(String),
    #[error("server URL {0:?} uses https:// but no --tls-ca was given to trust its certificate")]
    MissingCa(String),
    #[error("--tls-ca/--tls-domain need an https:// server URL, got {0:?}")]
    TlsWithoutHttps(String),
    #[error("cannot read {what} {path}: {source}")]
    ReadFile {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "{path} holds no PEM certificate (\"-----BEGIN CERTIFICATE-----\"): --tls-ca takes the \
         CA's certificate, e.g. the ca.pem of `evolve-server tls init`"
    )]
    NoCaCertificate { path: PathBuf },
    #[error("the token is empty")]
    EmptyToken,
    #[error("the token contains characters not allowed in a gRPC header")]
    InvalidToken,
    #[error("invalid TLS settings: {0}")]
    Tls(#[source] tonic::transport::Error),
    #[error("cannot connect to {url}: {source}")]
    Connect {
        url: String,
        #[source]
        source: tonic::transport::Error,
    },
    #[error("cannot connect to {url}: {problem}")]
    Refused {
        url: String,
        problem: ConnectionProblem,
    },
}

/// Where the coordinator is and how to authenticate to it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClientConfig {
    /// `http://host:port` or `https://host:port`.
    pub server: String,
    /// The bearer token, if the server wants one.
    pub token: Option<String>,
    /// PEM file of the CA that signed the server's certificate (https only).
    pub tls_ca: Option<PathBuf>,
    /// The name to check the server's certificate against (default: the URL's host).
    pub tls_domain: Option<String>,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig::new(DEFAULT_SERVER)
    }
}

/// The command-line flags of a client, for `#[command(flatten)]`.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct ClientArgs {
    /// The coordinator's address (https:// uses TLS).
    #[arg(long, env = "EVOLVE_SERVER", default_value = DEFAULT_SERVER, value_name = "URL")]
    pub server: String,
    #[command(flatten)]
    pub access: AccessArgs,
}

/// How a client proves who it is and checks the server: the token and TLS flags, for
/// `#[command(flatten)]` (in [`ClientArgs`], and in commands whose server is optional).
#[derive(Clone, Debug, Default, clap::Args)]
pub struct AccessArgs {
    /// Bearer token the server expects.
    #[arg(
        long,
        env = "EVOLVE_TOKEN",
        hide_env_values = true,
        conflicts_with = "token_file"
    )]
    pub token: Option<String>,
    /// File holding the bearer token (surrounding whitespace is ignored).
    #[arg(long, env = "EVOLVE_TOKEN_FILE", value_name = "PATH")]
    pub token_file: Option<PathBuf>,
    /// PEM file of the CA that signed the server's TLS certificate.
    #[arg(long, env = "EVOLVE_TLS_CA", value_name = "PEM")]
    pub tls_ca: Option<PathBuf>,
    /// Name to verify the server's certificate against (default: the URL's host).
    #[arg(long, env = "EVOLVE_TLS_DOMAIN", value_name = "NAME")]
    pub tls_domain: Option<String>,
}

impl ClientArgs {
    /// Resolves the flags into a configuration (reads the token file).
    pub fn to_config(&self) -> Result<ClientConfig, ConnectError> {
        self.access.to_config(&self.server)
    }
}

impl AccessArgs {
    /// The configuration for `server` with these flags (reads the token file).
    pub fn to_config(&self, server: &str) -> Result<ClientConfig, ConnectError> {
        let token = match (&self.token, &self.token_file) {
            (Some(token), _) => Some(token.clone()),
            (None, Some(path)) => {
                let text =
                    std::fs::read_to_string(path).map_err(|source| ConnectError::ReadFile {
                        what: "token file",
                        path: path.clone(),
                        source,
                    })?;
                Some(text.trim().to_owned())
            }
            (None, None) => None,
        };
        let config = ClientConfig {
            server: server.to_owned(),
            token,
            tls_ca: self.tls_ca.clone(),
            tls_domain: self.tls_domain.clone(),
        };
        config.validate()?;
        Ok(config)
    }
}

impl TryFrom<&ClientArgs> for ClientConfig {
    type Error = ConnectError;

    fn try_from(args: &ClientArgs) -> Result<ClientConfig, ConnectError> {
        args.to_config()
    }
}

impl ClientConfig {
    /// A plain configuration for `server` with no token and no TLS settings.
    pub fn new(server: impl Into<String>) -> ClientConfig {
        ClientConfig {
            server: server.into(),
            token: None,
            tls_ca: None,
            tls_domain: None,
        }
    }

    /// The same configuration with a bearer token.
    pub fn with_token(self, token: impl Into<String>) -> ClientConfig {
        ClientConfig {
            token: Some(token.into()),
            ..self
        }
    }

    /// Checks the URL, the TLS settings and the token without connecting.
    pub fn validate(&self) -> Result<(), ConnectError> {
        self.uri()?;
        self.interceptor()?;
        Ok(())
    }

    fn uri(&self) -> Result<Uri, ConnectError> {
        let uri: Uri =
            self.server
                .parse()
                .map_err(|error: tonic::codegen::http::uri::InvalidUri| {
                    ConnectError::InvalidUrl {
                        url: self.server.clone(),
                        reason: error.to_string(),
                    }
                })?;
        if uri.host().is_none() {
            return Err(ConnectError::InvalidUrl {
                url: self.server.clone(),
                reason: "no host".to_owned(),
            });
        }
        match uri.scheme_str() {
            Some("http") if self.tls_ca.is_some() || self.tls_domain.is_some() => {
                Err(ConnectError::TlsWithoutHttps(self.server.clone()))
            }
            Some("http") => Ok(uri),
            Some("https") if self.tls_ca.is_none() => {
                Err(ConnectError::MissingCa(self.server.clone()))
            }
            Some("https") => Ok(uri),
            _ => Err(ConnectError::UnsupportedScheme(self.server.clone())),
        }
    }

    /// Whether the connection uses TLS.
    pub fn uses_tls(&self) -> bool {
        self.server.starts_with("https://")
    }

    /// The interceptor that adds this configuration's token to every call.
    pub fn interceptor(&self) -> Result<AuthInterceptor, ConnectError> {
        AuthInterceptor::new(self.token.as_deref())
    }

    /// The tonic endpoint (address, TLS, timeouts) without connecting.
    pub fn endpoint(&self) -> Result<Endpoint, ConnectError> {
        let uri = self.uri()?;
        let mut endpoint = Endpoint::from(uri.clone())
            .connect_timeout(Duration::from_secs(5))
            .tcp_nodelay(true)
            .http2_keep_alive_interval(Duration::from_secs(20))
            .keep_alive_timeout(Duration::from_secs(20));
        if let Some(ca_path) = &self.tls_ca {
            let pem = std::fs::read(ca_path).map_err(|source| ConnectError::ReadFile {
                what: "CA certificate",
                path: ca_path.clone(),
                source,
            })?;
            if !pem
                .windows(CERTIFICATE_PEM_LABEL.len())
                .any(|window| window == CERTIFICATE_PEM_LABEL)
            {
                return Err(ConnectError::NoCaCertificate {
                    path: ca_path.clone(),
                });
            }
            let domain = self.server_name().unwrap_or_default();
            let tls = ClientTlsConfig::new()
                .ca_certificate(Certificate::from_pem(pem))
                .domain_name(domain);
            endpoint = endpoint.tls_config(tls).map_err(ConnectError::Tls)?;
        }
        Ok(endpoint)
    }

    /// Opens a connection (fails at once if the server cannot be reached; when the reason is
    /// one the user can fix, with that reason: [`ConnectError::Refused`]). The channel
    /// reconnects by itself afterwards when the server goes away and comes back.
    pub async fn channel(&self) -> Result<Channel, ConnectError> {
        match self.endpoint()?.connect().await {
            Ok(channel) => Ok(channel),
            Err(source) => Err(match self.diagnose(&source).await {
                Some(problem) => ConnectError::Refused {
                    url: self.server.clone(),
                    problem,
                },
                None => ConnectError::Connect {
                    url: self.server.clone(),
                    source,
                },
            }),
        }
    }

    /// What a failed connection to this server says the user must change; `None` when it is
    /// something else.
    pub async fn diagnose(
        &self,
        error: &(dyn std::error::Error + Send + Sync + 'static),
    ) -> Option<ConnectionProblem> {
        diagnose::diagnose(self, error).await
    }

    /// What a failed call on this server says the user must change; `None` when it is something
    /// else, such as a request the server refused.
    pub async fn diagnose_call(&self, status: &Status) -> Option<ConnectionProblem> {
        diagnose::diagnose_call(self, status).await
    }

    /// The name the server's certificate is checked against: `--tls-domain`, else the URL's
    /// host (without an IPv6 address's brackets).
    pub fn server_name(&self) -> Option<String> {
        match &self.tls_domain {
            Some(domain) => Some(domain.clone()),
            None => {
                let uri = self.uri().ok()?;
                Some(uri.host()?.trim_matches(['[', ']']).to_owned())
            }
        }
    }

    /// A channel that connects on first use (never fails here; calls fail while the server is
    /// unreachable).
    pub fn lazy_channel(&self) -> Result<Channel, ConnectError> {
        Ok(self.endpoint()?.connect_lazy())
    }

    /// An authenticated worker-service client on `channel`.
    pub fn worker_client_on(&self, channel: Channel) -> Result<WorkerClient, ConnectError> {
        Ok(
            WorkerServiceClient::with_interceptor(channel, self.interceptor()?)
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
        )
    }

    /// An authenticated user-service client on `channel`.
    pub fn user_client_on(&self, channel: Channel) -> Result<UserClient, ConnectError> {
        Ok(
            UserServiceClient::with_interceptor(channel, self.interceptor()?)
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
        )
    }

    /// Connects and returns an authenticated worker-service client.
    pub async fn worker_client(&self) -> Result<WorkerClient, ConnectError> {
        let channel = self.channel().await?;
        self.worker_client_on(channel)
    }

    /// Connects and returns an authenticated user-service client.
    pub async fn user_client(&self) -> Result<UserClient, ConnectError> {
        let channel = self.channel().await?;
        self.user_client_on(channel)
    }
}

/// Adds `authorization: Bearer <token>` to every request (nothing when there is no token).
#[derive(Clone, Debug, Default)]
pub struct AuthInterceptor {
    header: Option<MetadataValue<Ascii>>,
}

impl AuthInterceptor {
    /// An interceptor for `token` (`None`: send no authorization header).
    pub fn new(token: Option<&str>) -> Result<AuthInterceptor, ConnectError> {
        let header = match token {
            None => None,
            Some("") => return Err(ConnectError::EmptyToken),
            Some(token) => {
                let mut value: MetadataValue<Ascii> = format!("Bearer {token}")
                    .parse()
                    .map_err(|_| ConnectError::InvalidToken)?;
                value.set_sensitive(true);
                Some(value)
            }
        };
        Ok(AuthInterceptor { header })
    }
}

impl Interceptor for AuthInterceptor {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(header) = &self.header {
            request
                .metadata_mut()
                .insert("authorization", header.clone());
        }
        Ok(request)
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        client: ClientArgs,
    }

    #[test]
    fn flags_resolve_to_a_config() {
        let cli = Cli::try_parse_from(["x", "--server", "http://10.0.0.1:9", "--token", "s3"])
            .expect("flags parse");
        let config = cli.client.to_config().expect("valid config");
        assert_eq!(
            config,
            ClientConfig::new("http://10.0.0.1:9").with_token("s3")
        );
    }

    #[test]
    fn token_file_is_read_and_trimmed() {
        let dir = std::env::temp_dir().join(format!("evolve-connect-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("token");
        std::fs::write(&path, "abc\n").expect("write token");
        let args = ClientArgs {
            server: DEFAULT_SERVER.into(),
            access: AccessArgs {
                token_file: Some(path),
                ..Default::default()
            },
        };
        assert_eq!(
            args.to_config().expect("config").token.as_deref(),
            Some("abc")
        );
        let missing = ClientArgs {
            server: DEFAULT_SERVER.into(),
            access: AccessArgs {
                token_file: Some(dir.join("missing")),
                ..Default::default()
            },
        };
        assert!(matches!(
            missing.to_config(),
            Err(ConnectError::ReadFile { .. })
        ));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn bad_urls_and_tls_mismatches_are_rejected() {
        let bad = |config: ClientConfig| config.validate().expect_err("should be rejected");
        assert!(matches!(
            bad(ClientConfig::new("ftp://host:1")),
            ConnectError::UnsupportedScheme(_)
        ));
        assert!(matches!(
            bad(ClientConfig::new("not a url")),
            ConnectError::InvalidUrl { .. }
        ));
        assert!(matches!(
            bad(ClientConfig::new("https://host:1")),
            ConnectError::MissingCa(_)
        ));
        let http_with_ca = ClientConfig {
            tls_ca: Some("ca.pem".into()),
            ..ClientConfig::default()
        };
        assert!(matches!(
            bad(http_with_ca),
            ConnectError::TlsWithoutHttps(_)
        ));
        assert!(matches!(
            bad(ClientConfig::default().with_token("")),
            ConnectError::EmptyToken
        ));
        assert!(matches!(
            bad(ClientConfig::default().with_token("a\nb")),
            ConnectError::InvalidToken
        ));
        ClientConfig::default()
            .with_token("fine")
            .validate()
            .expect("valid");
    }

    #[test]
    fn a_ca_file_without_a_certificate_is_refused_before_connecting() {
        let dir = std::env::temp_dir().join(format!("evolve-connect-ca-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let key = dir.join("server.key");
        std::fs::write(
            &key,
            "-----BEGIN PRIVATE KEY-----\nAAAA\n-----END PRIVATE KEY-----\n",
        )
        .expect("write");
        let config = ClientConfig {
            tls_ca: Some(key.clone()),
            ..ClientConfig::new("https://127.0.0.1:1")
        };
        let error = config.endpoint().expect_err("no certificate in the file");
        assert!(
            matches!(&error, ConnectError::NoCaCertificate { path } if *path == key),
            "{error}"
        );
        assert!(
            error
                .to_string()
                .contains("--tls-ca takes the CA's certificate")
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn interceptor_adds_the_bearer_header() {
        let mut interceptor = AuthInterceptor::new(Some("tok")).expect("valid token");
        let request = interceptor.call(Request::new(())).expect("intercepted");
        let value = request
            .metadata()
            .get("authorization")
            .expect("header present");
        assert_eq!(value.to_str().expect("ascii"), "Bearer tok");
        let mut none = AuthInterceptor::new(None).expect("no token");
        assert!(
            none.call(Request::new(()))
                .expect("ok")
                .metadata()
                .get("authorization")
                .is_none()
        );
    }
}
