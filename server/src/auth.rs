//! The bearer-token check on both evolve services: with a token configured, every call must carry
//! `authorization: Bearer <token>` or gets UNAUTHENTICATED before any handler runs.

use tonic::{Request, Status, service::Interceptor};

/// Checks the `authorization` metadata against the configured token (none = open).
#[derive(Clone, Debug)]
pub struct TokenCheck {
    expected: Option<String>,
}

impl TokenCheck {
    /// A check for `token`; `None` lets every call through.
    pub fn new(token: Option<String>) -> TokenCheck {
        TokenCheck {
            expected: token.map(|t| format!("Bearer {t}")),
        }
    }
}

/// Compares in time independent of where the first difference is.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Interceptor for TokenCheck {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(expected) = &self.expected else {
            return Ok(request);
        };
        match request.metadata().get("authorization") {
            None => Err(Status::unauthenticated(
                "missing authorization metadata: this server needs `authorization: Bearer <token>`",
            )),
            Some(value) if constant_time_eq(value.as_bytes(), expected.as_bytes()) => Ok(request),
            Some(_) => Err(Status::unauthenticated("wrong token")),
        }
    }
}
