//! Why a connection to the coordinator failed, in a sentence that says what to change: a URL
//! scheme that does not match what the server speaks (found by asking the server's port), or a
//! server certificate the client cannot trust (found in the TLS error). Shared by the worker and
//! the CLI. This module explains failures; it does not retry or decide whether to give up.

use std::{error::Error, time::Duration};

use rustls::CertificateError;
use thiserror::Error;
use tokio::{
    io::{AsyncReadExt, AsyncWriteExt},
    net::TcpStream,
};
use tonic::{Code, Status, transport::Uri};

use crate::connect::ClientConfig;

/// How `evolve-server tls init` is named in advice (the command that makes a CA and a server
/// certificate signed by it).
const TLS_INIT: &str = "evolve-server tls init";

/// How long asking the server's port which protocol it speaks may take.
const PROBE_TIMEOUT: Duration = Duration::from_secs(2);

/// A failed connection the user can fix, and how.
#[derive(Clone, Debug, Error, PartialEq, Eq)]
pub enum ConnectionProblem {
    #[error(
        "the server speaks TLS, but the URL says http://: connect to {https_url} with --tls-ca \
         CA.pem (the ca.pem `{TLS_INIT}` wrote beside the server's certificate)"
    )]
    ServerSpeaksTls { https_url: String },
    #[error(
        "the server speaks plain text (it was started without --tls-cert), but the URL says \
         https://: connect to {http_url} without --tls-ca, or start the server with --tls-cert \
         and --tls-key"
    )]
    ServerSpeaksPlainText { http_url: String },
    #[error(
        "the server's certificate is not signed by the CA in {ca}: pass --tls-ca the ca.pem \
         written together with the server's certificate by `{TLS_INIT}`"
    )]
    UnknownCa { ca: String },
    #[error(
        "the server's certificate is not valid for the name {name:?} (it is for {presented}): \
         connect with one of its names (in the URL or --tls-domain), or make a certificate for \
         it: `{TLS_INIT} --names {name} --out DIR --force`, and restart the server with it"
    )]
    NameMismatch { name: String, presented: String },
    #[error(
        "the server's certificate is a CA certificate (CaUsedAsEndEntity), as `openssl req \
         -x509` makes by default: a server needs a certificate signed by a CA. Make both with \
         `{TLS_INIT} --names HOST --out DIR`, start the server with --tls-cert DIR/server.pem \
         --tls-key DIR/server.key and give the clients --tls-ca DIR/ca.pem"
    )]
    CaUsedAsEndEntity,
    #[error(
        "the server's certificate has expired{since}: make a new one with `{TLS_INIT} --names \
         HOST --out DIR --force`, restart the server with it and give the clients the new ca.pem"
    )]
    Expired { since: String },
    #[error(
        "the server's certificate is not valid yet{until}: check the clocks of the server's \
         machine and of this one"
    )]
    NotValidYet { until: String },
}

/// What `error`, a failed connection to `config`'s server, says the user must change; `None`
/// when it is something else (the server is down, say), and the error speaks for itself.
pub async fn diagnose(
    config: &ClientConfig,
    error: &(dyn Error + Send + Sync + 'static),
) -> Option<ConnectionProblem> {
    if let Some(problem) = certificate_problem(config, error) {
        return Some(problem);
    }
    let server = config.server.as_str();
    let uri: Uri = server.parse().ok()?;
    let https = uri.scheme_str() == Some("https");
    match (https, probe(&uri).await?) {
        (false, Spoken::Tls) => Some(ConnectionProblem::ServerSpeaksTls {
            https_url: with_scheme(&uri, "https"),
        }),
        (true, Spoken::PlainHttp2) => Some(ConnectionProblem::ServerSpeaksPlainText {
            http_url: with_scheme(&uri, "http"),
        }),
        _ => None,
    }
}

/// What a failed call's `status` says the user must change, as [`diagnose`]; `None` also for
/// every status the server itself answered (a refused request is no connection problem).
pub async fn diagnose_call(config: &ClientConfig, status: &Status) -> Option<ConnectionProblem> {
    if may_be_transport_failure(status.code()) {
        diagnose(config, status).await
    } else {
        None
    }
}

/// Whether a call that failed with `code` may have failed on the way (what tonic makes of no
/// connection or a broken HTTP/2 stream) rather than been answered by the server.
fn may_be_transport_failure(code: Code) -> bool {
    matches!(code, Code::Unavailable | Code::Internal | Code::Unknown)
}

/// The certificate problem a TLS error in `error`'s chain names, if any.
fn certificate_problem(
    config: &ClientConfig,
    error: &(dyn Error + 'static),
) -> Option<ConnectionProblem> {
    let rustls::Error::InvalidCertificate(certificate) = find_tls_error(error)? else {
        return None;
    };
    let problem = match certificate {
        CertificateError::UnknownIssuer => ConnectionProblem::UnknownCa {
            ca: config
                .tls_ca
                .as_ref()
                .map_or_else(|| "--tls-ca".to_owned(), |p| p.display().to_string()),
        },
        CertificateError::NotValidForNameContext {
            expected,
            presented,
        } => ConnectionProblem::NameMismatch {
            name: expected.to_str().into_owned(),
            presented: if presented.is_empty() {
                "no name".to_owned()
            } else {
                presented
                    .iter()
                    .map(|name| presented_name(name))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
        },
        CertificateError::NotValidForName => ConnectionProblem::NameMismatch {
            name: config.server_name().unwrap_or_default(),
            presented: "other names".to_owned(),
        },
        CertificateError::ExpiredContext { not_after, .. } => ConnectionProblem::Expired {
            since: format!(" (valid until {})", utc_date(not_after.as_secs())),
        },
        CertificateError::Expired => ConnectionProblem::Expired {
            since: String::new(),
        },
        CertificateError::NotValidYetContext { not_before, .. } => ConnectionProblem::NotValidYet {
            until: format!(" (valid from {})", utc_date(not_before.as_secs())),
        },
        CertificateError::NotValidYet => ConnectionProblem::NotValidYet {
            until: String::new(),
        },
        CertificateError::Other(other)
            if other.0.downcast_ref::<webpki::Error>()
                == Some(&webpki::Error::CaUsedAsEndEntity) =>
        {
            ConnectionProblem::CaUsedAsEndEntity
        }
        _ => return None,
    };
    Some(problem)
}

/// A name of a certificate as webpki reports it (`DnsName("host")`, `IpAddress(10.0.0.5)`),
/// as the name alone.
fn presented_name(reported: &str) -> String {
    let name = ["DnsName(", "IpAddress("]
        .iter()
        .find_map(|kind| reported.strip_prefix(kind)?.strip_suffix(')'))
        .map_or(reported, |name| name.trim_matches('"'));
    // webpki writes IPv6 addresses its own way (`0::1`); show them as they would be typed.
    name.parse::<std::net::IpAddr>()
        .map_or_else(|_| name.to_owned(), |address| address.to_string())
}

/// The rustls error somewhere in `error`'s chain (also inside an I/O error, whose `source` skips
/// the error it wraps).
fn find_tls_error<'a>(error: &'a (dyn Error + 'static)) -> Option<&'a rustls::Error> {
    let mut next = Some(error);
    while let Some(error) = next {
        if let Some(tls) = error.downcast_ref::<rustls::Error>() {
            return Some(tls);
        }
        if let Some(inner) = error
            .downcast_ref::<std::io::Error>()
            .and_then(std::io::Error::get_ref)
        {
            let inner: &(dyn Error + 'static) = inner;
            if let Some(tls) = find_tls_error(inner) {
                return Some(tls);
            }
        }
        next = error.source();
    }
    None
}

/// What a server's port answered to the start of a plain-text HTTP/2 connection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Spoken {
    /// A TLS record (an alert): the port expects a TLS handshake.
    Tls,
    /// An HTTP/2 SETTINGS frame: the port speaks gRPC in plain text.
    PlainHttp2,
}

/// The HTTP/2 connection preface and an empty SETTINGS frame, what a plain-text client sends
/// first.
const HTTP2_PREFACE: &[u8] =
    b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00";

/// Asks the port of `uri` which protocol it speaks; `None` when it cannot be reached or its
/// answer is neither.
async fn probe(uri: &Uri) -> Option<Spoken> {
    let host = uri.host()?.trim_matches(['[', ']']).to_owned();
    let port = uri
        .port_u16()
        .unwrap_or(if uri.scheme_str() == Some("https") {
            443
        } else {
            80
        });
    let answer = tokio::time::timeout(PROBE_TIMEOUT, async move {
        let mut stream = TcpStream::connect((host.as_str(), port)).await.ok()?;
        stream.write_all(HTTP2_PREFACE).await.ok()?;
        let mut answer = [0u8; 5];
        let mut read = 0;
        while read < answer.len() {
            match stream.read(&mut answer[read..]).await {
                Ok(0) | Err(_) => break,
                Ok(n) => read += n,
            }
        }
        Some(answer[..read].to_vec())
    })
    .await
    .ok()??;
    classify_answer(&answer)
}

/// Which protocol the first bytes a server sent back belong to.
fn classify_answer(answer: &[u8]) -> Option<Spoken> {
    match answer {
        // A TLS record: content type alert (21) or handshake (22), protocol version 3.x.
        [21 | 22, 3, ..] => Some(Spoken::Tls),
        // An HTTP/2 frame header: a 24-bit length, then the type, 4 for SETTINGS.
        [_, _, _, 4, ..] => Some(Spoken::PlainHttp2),
        _ => None,
    }
}

/// `uri` with another scheme (`http` or `https`), for advice.
fn with_scheme(uri: &Uri, scheme: &str) -> String {
    let authority = uri.authority().map_or("", |a| a.as_str());
    format!("{scheme}://{authority}")
}

/// A Unix time as a UTC date, `YYYY-MM-DD` (the proleptic Gregorian calendar).
fn utc_date(unix_seconds: u64) -> String {
    // Days since 1970-01-01 to a civil date (H. Hinnant's algorithm).
    let days = (unix_seconds / 86_400) as i64 + 719_468;
    let era = days.div_euclid(146_097);
    let day_of_era = days.rem_euclid(146_097);
    let year_of_era =
        (day_of_era - day_of_era / 1460 + day_of_era / 36_524 - day_of_era / 146_096) / 365;
    let day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
    let month_index = (5 * day_of_year + 2) / 153;
    let day = day_of_year - (153 * month_index + 2) / 5 + 1;
    let month = if month_index < 10 {
        month_index + 3
    } else {
        month_index - 9
    };
    let year = year_of_era + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_utc_calendar_days() {
        assert_eq!(utc_date(0), "1970-01-01");
        assert_eq!(utc_date(951_782_400), "2000-02-29");
        assert_eq!(utc_date(1_735_689_599), "2024-12-31");
        assert_eq!(utc_date(1_735_689_600), "2025-01-01");
    }

    #[test]
    fn answers_are_told_apart_by_their_first_bytes() {
        // A TLS alert record (decode_error), as a TLS server sends to plain text.
        assert_eq!(classify_answer(&[21, 3, 3, 0, 2]), Some(Spoken::Tls));
        // An HTTP/2 SETTINGS frame of 18 bytes, as a gRPC server sends first.
        assert_eq!(classify_answer(&[0, 0, 18, 4, 0]), Some(Spoken::PlainHttp2));
        assert_eq!(classify_answer(b"HTTP/"), None);
        assert_eq!(classify_answer(&[]), None);
    }

    #[test]
    fn only_failures_on_the_way_are_looked_into() {
        for code in [Code::Unavailable, Code::Internal, Code::Unknown] {
            assert!(may_be_transport_failure(code), "{code:?}");
        }
        for code in [
            Code::InvalidArgument,
            Code::Unauthenticated,
            Code::NotFound,
            Code::FailedPrecondition,
            Code::DeadlineExceeded,
        ] {
            assert!(!may_be_transport_failure(code), "{code:?}");
        }
    }

    #[test]
    fn tls_errors_are_found_inside_io_errors() {
        let tls = rustls::Error::InvalidCertificate(CertificateError::UnknownIssuer);
        let io = std::io::Error::new(std::io::ErrorKind::InvalidData, tls);
        let config = ClientConfig {
            tls_ca: Some("ca.pem".into()),
            ..ClientConfig::new("https://127.0.0.1:1")
        };
        assert_eq!(
            certificate_problem(&config, &io),
            Some(ConnectionProblem::UnknownCa {
                ca: "ca.pem".to_owned()
            })
        );
        let plain = std::io::Error::other("connection refused");
        assert_eq!(presented_name("DnsName(\"localhost\")"), "localhost");
        assert_eq!(presented_name("IpAddress(10.0.0.5)"), "10.0.0.5");
        assert_eq!(presented_name("IpAddress(0::1)"), "::1");
        assert_eq!(presented_name("DirectoryName"), "DirectoryName");
        assert_eq!(certificate_problem(&config, &plain), None);
    }
}
