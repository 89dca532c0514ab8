//! The replays the dashboard asks for, in memory: a queue of trials to re-run with their trace
//! recorded, leased to workers over `evolve.v1.ReplayService`, and the traces they send back,
//! kept for the browser.
//!
//! The coordinator never simulates: a replay is the stored trial's own job (task and seed, as
//! [`crate::Store::trial_job`] reads it) run again by a worker. Nothing here is written to the
//! database or needed to resume a run: a restart forgets the queue and the traces, and the next
//! request for a replay queues it again. A trace is checked only for its envelope (valid JSON,
//! format `evolve-replay/1`, at least one frame) and relayed unchanged.

use std::{
    collections::{BTreeMap, VecDeque},
    sync::{Arc, Mutex, PoisonError},
    time::{Duration, Instant},
};

use evo::GenomeId;
use proto::v1 as pb;
use tokio::sync::{Notify, watch};
use tonic::{Request, Response, Status};

use crate::{service::MAX_LEASE_WAIT_MS, store::LeasedJob, wire};

/// The format of a trace document.
pub const REPLAY_FORMAT: &str = "evolve-replay/1";
/// The most frames a replay asks for: about 20 s of a fitness trial at 15 frames a second.
pub const MAX_FRAMES: u32 = 1500;
/// How long a leased replay may stay without a trace before it is handed out again.
const REPLAY_LEASE: Duration = Duration::from_secs(60);
/// Traces kept; the oldest goes first.
const KEPT_TRACES: usize = 32;

/// Which replay: a genome's trial.
pub type ReplayKey = (GenomeId, u32);

/// Where one replay stands.
#[derive(Clone, Debug)]
pub enum ReplayState {
    /// Waiting for a worker (leased since when, if leased).
    Pending,
    /// The trace document (JSON).
    Ready(Arc<String>),
    /// The worker could not run it.
    Failed(String),
}

#[derive(Debug)]
struct Entry {
    replay_id: u64,
    job: LeasedJob,
    leased_at: Option<Instant>,
    state: ReplayState,
}

#[derive(Debug, Default)]
struct Book {
    next_id: u64,
    entries: BTreeMap<ReplayKey, Entry>,
    ids: BTreeMap<u64, ReplayKey>,
    queue: VecDeque<u64>,
    finished: VecDeque<ReplayKey>,
}

/// The replay queue and the traces, shared by the dashboard and the replay service.
#[derive(Debug)]
pub struct Replays {
    book: Mutex<Book>,
    /// Turns true when the server shuts down: held leases answer at once.
    stopping: watch::Receiver<bool>,
    /// Woken when a replay is queued (held leases wait on it).
    queued: Notify,
    /// Woken when a trace or a failure arrives (waiting dashboard requests wait on it).
    finished: Notify,
}

impl Replays {
    /// An empty queue; `stopping` turns true when the server shuts down.
    pub fn new(stopping: watch::Receiver<bool>) -> Replays {
        Replays {
            book: Mutex::default(),
            stopping,
            queued: Notify::new(),
            finished: Notify::new(),
        }
    }

    fn book(&self) -> std::sync::MutexGuard<'_, Book> {
        self.book.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The state of replay `key`, queueing `job` for it when there is none yet (or its lease
    /// has run out).
    pub fn request(&self, key: ReplayKey, job: impl FnOnce() -> LeasedJob) -> ReplayState {
        let mut book = self.book();
        if let Some(entry) = book.entries.get_mut(&key) {
            let expired = entry
                .leased_at
                .is_some_and(|since| since.elapsed() > REPLAY_LEASE);
            if matches!(entry.state, ReplayState::Pending) && expired {
                entry.leased_at = None;
                let id = entry.replay_id;
                book.queue.push_back(id);
                drop(book);
                self.queued.notify_waiters();
                return ReplayState::Pending;
            }
            return entry.state.clone();
        }
        book.next_id += 1;
        let replay_id = book.next_id;
        book.entries.insert(
            key,
            Entry {
                replay_id,
                job: job(),
                leased_at: None,
                state: ReplayState::Pending,
            },
        );
        book.ids.insert(replay_id, key);
        book.queue.push_back(replay_id);
        drop(book);
        self.queued.notify_waiters();
        ReplayState::Pending
    }

    /// The state of replay `key` once it is no longer pending, or pending after `timeout`.
    pub async fn wait(&self, key: ReplayKey, timeout: Duration) -> Option<ReplayState> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let finished = self.finished.notified();
            let state = self.book().entries.get(&key).map(|e| e.state.clone());
            match state {
                Some(ReplayState::Pending) => {}
                other => return other,
            }
            if tokio::time::timeout_at(deadline, finished).await.is_err() {
                return Some(ReplayState::Pending);
            }
        }
    }

    /// The next queued replay, if any, marked leased.
    #[doc(hidden)]
    pub fn lease(&self) -> Option<pb::ReplayJob> {
        let mut book = self.book();
        while let Some(id) = book.queue.pop_front() {
            let Some(key) = book.ids.get(&id).copied() else {
                continue;
            };
            let Some(entry) = book.entries.get_mut(&key) else {
                continue;
            };
            if !matches!(entry.state, ReplayState::Pending) {
                continue;
            }
            entry.leased_at = Some(Instant::now());
            return Some(pb::ReplayJob {
                replay_id: id,
                job: Some(wire::job(entry.job.clone())),
                max_frames: MAX_FRAMES,
            });
        }
        None
    }

    /// Stores the outcome of replay `replay_id`.
    #[doc(hidden)]
    pub fn finish(&self, replay_id: u64, state: ReplayState) -> Result<(), Status> {
        let mut book = self.book();
        let key = *book
            .ids
            .get(&replay_id)
            .ok_or_else(|| Status::not_found(format!("no replay {replay_id}")))?;
        let entry = book
            .entries
            .get_mut(&key)
            .ok_or_else(|| Status::not_found(format!("no replay {replay_id}")))?;
        if !matches!(entry.state, ReplayState::Pending) {
            return Err(Status::failed_precondition(format!(
                "replay {replay_id} already has its trace"
            )));
        }
        entry.state = state;
        book.finished.push_back(key);
        while book.finished.len() > KEPT_TRACES {
            if let Some(old) = book.finished.pop_front()
                && let Some(entry) = book.entries.remove(&old)
            {
                book.ids.remove(&entry.replay_id);
            }
        }
        drop(book);
        self.finished.notify_waiters();
        Ok(())
    }
}

/// Why a trace document is not one: `None` when its envelope is right.
pub fn trace_problem(trace_json: &str) -> Option<String> {
    let value: serde_json::Value = match serde_json::from_str(trace_json) {
        Ok(value) => value,
        Err(error) => return Some(format!("the trace is not JSON: {error}")),
    };
    if value.get("format").and_then(|f| f.as_str()) != Some(REPLAY_FORMAT) {
        return Some(format!("the trace is not of format {REPLAY_FORMAT}"));
    }
    match value.get("frames").and_then(|f| f.as_array()) {
        Some(frames) if !frames.is_empty() => None,
        _ => Some("the trace has no frames".to_owned()),
    }
}

/// `evolve.v1.ReplayService`.
#[derive(Clone, Debug)]
pub struct ReplayApi(pub Arc<Replays>);

#[tonic::async_trait]
impl pb::replay_service_server::ReplayService for ReplayApi {
    async fn lease_replay(
        &self,
        request: Request<pb::LeaseReplayRequest>,
    ) -> Result<Response<pb::LeaseReplayResponse>, Status> {
        let wait = Duration::from_millis(u64::from(
            request.into_inner().wait_ms.min(MAX_LEASE_WAIT_MS),
        ));
        let deadline = tokio::time::Instant::now() + wait;
        let mut stopping = self.0.stopping.clone();
        loop {
            let queued = self.0.queued.notified();
            if let Some(replay) = self.0.lease() {
                return Ok(Response::new(pb::LeaseReplayResponse {
                    replay: Some(replay),
                }));
            }
            if *stopping.borrow() {
                return Ok(Response::new(pb::LeaseReplayResponse { replay: None }));
            }
            tokio::select! {
                _ = queued => {}
                _ = stopping.changed() => {}
                _ = tokio::time::sleep_until(deadline) => {
                    return Ok(Response::new(pb::LeaseReplayResponse { replay: None }));
                }
            }
        }
    }

    async fn submit_replay(
        &self,
        request: Request<pb::SubmitReplayRequest>,
    ) -> Result<Response<pb::SubmitReplayResponse>, Status> {
        let request = request.into_inner();
        let state = if !request.error.is_empty() {
            if !request.trace_json.is_empty() {
                return Err(Status::invalid_argument(
                    "a replay has a trace or an error, not both",
                ));
            }
            ReplayState::Failed(request.error)
        } else {
            if let Some(problem) = trace_problem(&request.trace_json) {
                return Err(Status::invalid_argument(problem));
            }
            ReplayState::Ready(Arc::new(request.trace_json))
        };
        self.0.finish(request.replay_id, state)?;
        Ok(Response::new(pb::SubmitReplayResponse {}))
    }
}
