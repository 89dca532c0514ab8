//! TLS: a CA and a server certificate made in the test; a client trusting that CA talks to the
//! server, a plaintext client or one trusting another CA does not.

use super::common;

use common::*;
use evolve_server::config::TlsPem;
use proto::v1::{self as pb, user_service_client::UserServiceClient};
use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, IsCa, KeyPair};
use tonic::transport::{Certificate, Channel, ClientTlsConfig};

struct Pki {
    ca_pem: String,
    server: TlsPem,
}

fn make_pki() -> Pki {
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["localhost".to_owned()])
        .unwrap()
        .signed_by(&key, &ca)
        .unwrap();
    Pki {
        ca_pem: ca.pem(),
        server: TlsPem {
            cert: cert.pem().into_bytes(),
            key: key.serialize_pem().into_bytes(),
        },
    }
}

async fn tls_channel(
    server: &TestServer,
    ca_pem: &str,
) -> Result<Channel, tonic::transport::Error> {
    let tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(ca_pem))
        .domain_name("localhost");
    Channel::from_shared(format!("https://localhost:{}", server.addr.port()))
        .unwrap()
        .tls_config(tls)?
        .connect()
        .await
}

#[tokio::test]
async fn a_client_trusting_the_ca_gets_in_and_others_do_not() {
    let pki = make_pki();
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path().join("evolve.db"));
    config.tls = Some(pki.server.clone());
    let server = TestServer::start(config).await;

    let mut channel = None;
    for _ in 0..200 {
        if let Ok(c) = tls_channel(&server, &pki.ca_pem).await {
            channel = Some(c);
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    let mut users = UserServiceClient::new(channel.expect("a TLS connection"));
    let run = users
        .create_run(tiny_run(4, 2, 1, 1))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(run.run_id, 1);

    let stranger = make_pki();
    let refused = match tls_channel(&server, &stranger.ca_pem).await {
        Err(_) => true,
        Ok(channel) => UserServiceClient::new(channel)
            .list_runs(pb::ListRunsRequest {})
            .await
            .is_err(),
    };
    assert!(refused, "a client trusting another CA must not get in");

    let plain = Channel::from_shared(server.url()).unwrap().connect().await;
    let refused = match plain {
        Err(_) => true,
        Ok(channel) => UserServiceClient::new(channel)
            .list_runs(pb::ListRunsRequest {})
            .await
            .is_err(),
    };
    assert!(refused, "a plaintext client must not get in");
    server.stop().await.unwrap();
}
