//! The coordinator's error type and its one mapping to `tonic::Status`. Messages are meant for a
//! person: they name the job, run or field at fault.

use thiserror::Error;

/// Everything a request or the store can fail with.
#[derive(Debug, Error)]
pub enum Error {
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    InvalidArgument(String),
    #[error("{0}")]
    FailedPrecondition(String),
    #[error("{0}")]
    AlreadyExists(String),
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    #[error("cannot apply the database migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("stored data is inconsistent: {0}")]
    Corrupt(String),
}

impl From<Error> for tonic::Status {
    fn from(error: Error) -> tonic::Status {
        let message = error.to_string();
        match error {
            Error::NotFound(_) => tonic::Status::not_found(message),
            Error::InvalidArgument(_) => tonic::Status::invalid_argument(message),
            Error::FailedPrecondition(_) => tonic::Status::failed_precondition(message),
            Error::AlreadyExists(_) => tonic::Status::already_exists(message),
            Error::Database(_) | Error::Migrate(_) | Error::Corrupt(_) => {
                tracing::error!("{message}");
                tonic::Status::internal(message)
            }
        }
    }
}

/// Results of the coordinator.
pub type Result<T, E = Error> = std::result::Result<T, E>;
