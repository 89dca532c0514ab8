//! What the job queue accepts, checked before any database work: the limits on a call, a
//! worker's key, the fields of a result, and the error that names what was wrong with a batch.

use evo::{JobId, RunId};

use crate::error::{Error, Result};

use super::{Changes, JobResult, LeasedJob};

/// Most jobs a single lease call hands out.
pub const MAX_JOBS_PER_LEASE: u32 = 1000;

/// Most results a single submission may carry.
pub const MAX_RESULTS_PER_SUBMISSION: usize = 5000;

/// Most jobs a single heartbeat or hand-back may name [choice]: more than any worker holds
/// ([`MAX_WORKER_THREADS`] threads with a few dozen jobs each).
pub const MAX_JOBS_PER_CALL: usize = 100_000;

/// Most trial threads a worker may declare [choice]: its lease share grows with them, so an
/// unbounded count would hand one worker the whole queue.
pub const MAX_WORKER_THREADS: u32 = 1024;

/// Longest worker id a request may carry: the server's own are `w-` and 16 hex digits.
pub const MAX_WORKER_ID_BYTES: usize = 64;

/// Longest lease token a request may carry: the server's own are 32 hex digits.
pub(crate) const MAX_LEASE_TOKEN_BYTES: usize = 64;

/// A registered worker as it names itself on every call after Register: its id and the secret
/// of its registration.
#[derive(Clone, PartialEq, Eq)]
pub struct WorkerKey {
    pub id: String,
    pub secret: String,
}

impl std::fmt::Debug for WorkerKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerKey")
            .field("id", &self.id)
            .finish_non_exhaustive()
    }
}

impl WorkerKey {
    /// The key a request names.
    pub fn new(id: impl Into<String>, secret: impl Into<String>) -> WorkerKey {
        WorkerKey {
            id: id.into(),
            secret: secret.into(),
        }
    }

    /// The secret as stored: SHA-256, lowercase hex.
    pub(crate) fn secret_hash(&self) -> String {
        secret_sha256(&self.secret)
    }
}

/// SHA-256 of a secret, lowercase hex, as the workers table keeps it.
pub(crate) fn secret_sha256(secret: &str) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(secret.as_bytes())
        .iter()
        .map(|byte| format!("{byte:02x}"))
        .collect()
}

/// What an accepted batch did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SubmitOutcome {
    pub accepted: u32,
    /// The accepted results of each run, in run order (for the run's activity).
    pub accepted_per_run: Vec<(RunId, u64)>,
    pub changes: Changes,
    /// Jobs leased with the submission.
    pub jobs: Vec<LeasedJob>,
}

pub(crate) fn random_token() -> String {
    format!("{:032x}", rand::random::<u128>())
}

pub(crate) fn check_worker_id(worker: &WorkerKey) -> Result<()> {
    if worker.id.is_empty() {
        return Err(Error::InvalidArgument(
            "worker_id is empty; call Register first".into(),
        ));
    }
    if worker.id.len() > MAX_WORKER_ID_BYTES {
        return Err(Error::InvalidArgument(format!(
            "worker_id is {} bytes long; this server's ids are at most {MAX_WORKER_ID_BYTES}",
            worker.id.len()
        )));
    }
    if worker.secret.is_empty() {
        return Err(Error::InvalidArgument(
            "worker_secret is empty; give the secret Register answered".into(),
        ));
    }
    Ok(())
}

/// Checks a lease token's length (a longer one is none this server handed out).
pub(crate) fn check_lease_token(job_id: JobId, token: &str) -> Option<String> {
    if token.is_empty() {
        return Some(format!("job {job_id}: lease_token is empty"));
    }
    if token.len() > MAX_LEASE_TOKEN_BYTES {
        return Some(format!(
            "job {job_id}: lease_token is {} bytes long; this server's are at most \
             {MAX_LEASE_TOKEN_BYTES}",
            token.len()
        ));
    }
    None
}

/// Checks the fields of one result on their own (before any lookup).
pub(crate) fn check_result_fields(result: &JobResult) -> Option<String> {
    if result.job_id.0 <= 0 {
        return Some(format!("job {}: job ids are positive", result.job_id));
    }
    if !result.fitness.is_finite() {
        return Some(format!(
            "job {}: fitness {} is not finite",
            result.job_id, result.fitness
        ));
    }
    if result.fitness.abs() > evo::run::MAX_FITNESS_MAGNITUDE {
        return Some(format!(
            "job {}: fitness {:e} exceeds the bound of ±{:e} on a trial's fitness",
            result.job_id,
            result.fitness,
            evo::run::MAX_FITNESS_MAGNITUDE
        ));
    }
    if let Some(problem) = check_lease_token(result.job_id, &result.lease_token) {
        return Some(problem);
    }
    if result.termination.len() > 200 {
        return Some(format!(
            "job {}: termination is longer than 200 bytes",
            result.job_id
        ));
    }
    if let Some(summary) = &result.foraging {
        if !(summary.last_deposit_seconds.is_finite() && summary.last_deposit_seconds >= 0.0) {
            return Some(format!(
                "job {}: foraging last_deposit_seconds {} is not a finite non-negative number",
                result.job_id, summary.last_deposit_seconds
            ));
        }
        if !(0.0..=1.0).contains(&summary.none_fraction) {
            return Some(format!(
                "job {}: foraging none_fraction {} is not in [0, 1]",
                result.job_id, summary.none_fraction
            ));
        }
    }
    None
}

/// One problem found in a batch, with the status it maps to.
pub(crate) enum Problem {
    NotFound(String),
    Invalid(String),
    Expired(String),
    Duplicate(String),
}

impl Problem {
    pub(crate) fn rank(&self) -> u8 {
        match self {
            Problem::NotFound(_) => 0,
            Problem::Invalid(_) => 1,
            Problem::Expired(_) => 2,
            Problem::Duplicate(_) => 3,
        }
    }

    pub(crate) fn text(&self) -> &str {
        match self {
            Problem::NotFound(t)
            | Problem::Invalid(t)
            | Problem::Expired(t)
            | Problem::Duplicate(t) => t,
        }
    }
}

/// Most problems a rejected batch's error names: the message travels as an HTTP/2 header, and a
/// header list past the client's limit (16 KiB by default) ends the connection instead of
/// delivering the status.
pub(crate) const MAX_PROBLEMS_NAMED: usize = 10;

/// The error of a rejected batch: the most severe problem's status, the first
/// [`MAX_PROBLEMS_NAMED`] problems (most severe first) and the count of the others in the text.
pub(crate) fn batch_error(mut problems: Vec<Problem>) -> Error {
    problems.sort_by_key(Problem::rank);
    let mut text = format!(
        "batch rejected, nothing stored: {}",
        problems
            .iter()
            .take(MAX_PROBLEMS_NAMED)
            .map(Problem::text)
            .collect::<Vec<_>>()
            .join("; ")
    );
    if problems.len() > MAX_PROBLEMS_NAMED {
        text.push_str(&format!(
            "; and {} more problems",
            problems.len() - MAX_PROBLEMS_NAMED
        ));
    }
    match problems[0] {
        Problem::NotFound(_) => Error::NotFound(text),
        Problem::Invalid(_) => Error::InvalidArgument(text),
        Problem::Expired(_) => Error::FailedPrecondition(text),
        Problem::Duplicate(_) => Error::AlreadyExists(text),
    }
}
