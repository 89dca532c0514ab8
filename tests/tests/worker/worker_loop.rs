//! The worker loop against an in-process stand-in for the coordinator's worker service: every job
//! is run and submitted once, stale jobs in a batch are dropped while the rest are resubmitted,
//! shutdown hands back the jobs not started and submits the running ones, a forgotten worker
//! registers again, and a wrong token stops the worker with an error.
//!
//! The stand-in is deliberately simple (one lease per job, tokens "t<job_id>"); the real server's
//! behaviour is tested end to end in the `evolve-tests` package.

use std::{
    collections::{BTreeMap, BTreeSet, VecDeque},
    sync::{Arc, Mutex},
    time::Duration,
};

use evolve_worker::{ClientConfig, Executor, WorkerConfig, WorkerError, one_at_a_time, run_with};
use proto::v1::{
    FitnessTrial, HeartbeatRequest, HeartbeatResponse, Job, JobResult, LeaseJobsRequest,
    LeaseJobsResponse, RegisterRequest, RegisterResponse, ReleaseJobsRequest, ReleaseJobsResponse,
    SubmitResultsRequest, SubmitResultsResponse,
    job::Task,
    worker_service_server::{WorkerService, WorkerServiceServer},
};
use tokio::sync::oneshot;
use tonic::{Request, Response, Status};

const TOKEN: &str = "secret";

#[derive(Default)]
struct State {
    pending: VecDeque<Job>,
    /// job id → worker id holding it.
    leased: BTreeMap<i64, String>,
    done: BTreeMap<i64, JobResult>,
    /// Results accepted, in order (a job twice here would be a double count).
    accepted: Vec<i64>,
    released: Vec<i64>,
    /// Jobs whose lease the server revoked: heartbeats omit them, submissions are refused.
    revoked: BTreeSet<i64>,
    rejected_batches: usize,
    registrations: u32,
    /// Answer NOT_FOUND to the first worker id's next lease/heartbeat.
    forget_first_worker: bool,
    forgotten: BTreeSet<String>,
    /// Most jobs one lease hands out (like a server dealing the end of a generation).
    lease_cap: Option<usize>,
    /// Lease calls from a worker that still held leased jobs.
    leases_while_holding: usize,
}

#[derive(Clone)]
struct Mock {
    state: Arc<Mutex<State>>,
    submit_delay: Duration,
}

impl Mock {
    fn new(jobs: usize) -> Mock {
        let mut state = State::default();
        for id in 1..=jobs as i64 {
            state.pending.push_back(Job {
                job_id: id,
                lease_token: format!("t{id}"),
                seed: id as u64 * 10,
                task: Some(Task::FitnessTrial(FitnessTrial::default())),
            });
        }
        Mock {
            state: Arc::new(Mutex::new(state)),
            submit_delay: Duration::ZERO,
        }
    }

    fn check_token<T>(request: &Request<T>) -> Result<(), Status> {
        let expected = format!("Bearer {TOKEN}");
        match request.metadata().get("authorization").map(|v| v.to_str()) {
            Some(Ok(value)) if value == expected => Ok(()),
            _ => Err(Status::unauthenticated("missing or wrong token")),
        }
    }

    /// Refuses a call without the secret of the worker's registration.
    fn check_secret(worker_id: &str, secret: &str) -> Result<(), Status> {
        if secret != format!("secret of {worker_id}") {
            return Err(Status::not_found(format!(
                "no worker {worker_id} with this secret"
            )));
        }
        Ok(())
    }

    fn known(&self, worker_id: &str) -> Result<(), Status> {
        let mut state = self.state.lock().unwrap();
        if state.forget_first_worker
            && worker_id == "w1"
            && state.forgotten.insert(worker_id.into())
        {
            return Err(Status::not_found("unknown worker w1"));
        }
        if state.forgotten.contains(worker_id) {
            return Err(Status::not_found(format!("unknown worker {worker_id}")));
        }
        Ok(())
    }
}

#[tonic::async_trait]
impl WorkerService for Mock {
    async fn register(
        &self,
        request: Request<RegisterRequest>,
    ) -> Result<Response<RegisterResponse>, Status> {
        Mock::check_token(&request)?;
        let mut state = self.state.lock().unwrap();
        state.registrations += 1;
        Ok(Response::new(RegisterResponse {
            worker_id: format!("w{}", state.registrations),
            lease_seconds: 1,
            heartbeat_interval_ms: 100,
            worker_secret: format!("secret of w{}", state.registrations),
        }))
    }

    async fn lease_jobs(
        &self,
        request: Request<LeaseJobsRequest>,
    ) -> Result<Response<LeaseJobsResponse>, Status> {
        Mock::check_token(&request)?;
        let request = request.into_inner();
        self.known(&request.worker_id)?;
        Mock::check_secret(&request.worker_id, &request.worker_secret)?;
        let mut state = self.state.lock().unwrap();
        if state
            .leased
            .values()
            .any(|holder| *holder == request.worker_id)
        {
            state.leases_while_holding += 1;
        }
        let wanted = (request.max_jobs as usize).min(state.lease_cap.unwrap_or(usize::MAX));
        let mut jobs = Vec::new();
        while jobs.len() < wanted {
            let Some(job) = state.pending.pop_front() else {
                break;
            };
            state.leased.insert(job.job_id, request.worker_id.clone());
            jobs.push(job);
        }
        Ok(Response::new(LeaseJobsResponse {
            jobs,
            retry_after_ms: 20,
            no_open_runs: false,
        }))
    }

    async fn heartbeat(
        &self,
        request: Request<HeartbeatRequest>,
    ) -> Result<Response<HeartbeatResponse>, Status> {
        Mock::check_token(&request)?;
        let request = request.into_inner();
        self.known(&request.worker_id)?;
        Mock::check_secret(&request.worker_id, &request.worker_secret)?;
        let state = self.state.lock().unwrap();
        // Like the server: only the leases the heartbeat names are held.
        let held_job_ids = state
            .leased
            .iter()
            .filter(|(id, worker)| {
                **worker == request.worker_id
                    && !state.revoked.contains(id)
                    && request.job_ids.contains(id)
            })
            .map(|(id, _)| *id)
            .collect();
        Ok(Response::new(HeartbeatResponse { held_job_ids }))
    }

    async fn submit_results(
        &self,
        request: Request<SubmitResultsRequest>,
    ) -> Result<Response<SubmitResultsResponse>, Status> {
        Mock::check_token(&request)?;
        tokio::time::sleep(self.submit_delay).await;
        let request = request.into_inner();
        Mock::check_secret(&request.worker_id, &request.worker_secret)?;
        let mut state = self.state.lock().unwrap();
        for result in &request.results {
            let stale = state.revoked.contains(&result.job_id)
                || state.done.contains_key(&result.job_id)
                || result.lease_token != format!("t{}", result.job_id);
            if stale {
                state.rejected_batches += 1;
                return Err(Status::failed_precondition(format!(
                    "job {} is not leased with that token",
                    result.job_id
                )));
            }
        }
        let accepted = request.results.len() as u32;
        for result in request.results {
            state.leased.remove(&result.job_id);
            state.accepted.push(result.job_id);
            state.done.insert(result.job_id, result);
        }
        // Like a server that predates leasing with a submission: no jobs come back.
        Ok(Response::new(SubmitResultsResponse {
            accepted,
            jobs: Vec::new(),
        }))
    }

    async fn release_jobs(
        &self,
        request: Request<ReleaseJobsRequest>,
    ) -> Result<Response<ReleaseJobsResponse>, Status> {
        Mock::check_token(&request)?;
        let request = request.into_inner();
        Mock::check_secret(&request.worker_id, &request.worker_secret)?;
        let mut state = self.state.lock().unwrap();
        let mut released = 0;
        for (id, token) in request.job_ids.iter().zip(&request.lease_tokens) {
            if *token == format!("t{id}") && state.leased.remove(id).is_some() {
                let id = *id;
                state.released.push(id);
                released += 1;
            }
        }
        Ok(Response::new(ReleaseJobsResponse { released }))
    }
}

/// Serves `mock` on an ephemeral loopback port; returns its URL.
async fn serve(mock: Mock) -> String {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let address = listener.local_addr().expect("address");
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(WorkerServiceServer::new(mock))
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener))
            .await
            .expect("mock server runs");
    });
    format!("http://{address}")
}

/// An executor whose fitness is the seed, after `delay`.
fn seed_executor(delay: Duration) -> Executor {
    one_at_a_time(move |job: &Job| {
        std::thread::sleep(delay);
        Ok(JobResult {
            job_id: job.job_id,
            lease_token: job.lease_token.clone(),
            fitness: job.seed as f64,
            steps: 1,
            termination: "completed".to_owned(),
            foraging: None,
        })
    })
}

fn config(url: &str, threads: usize) -> WorkerConfig {
    let mut config = WorkerConfig::new(ClientConfig::new(url).with_token(TOKEN));
    config.threads = threads;
    config.drain_timeout = Duration::from_secs(10);
    config
}

async fn wait_until(what: &str, mut condition: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while !condition() {
        assert!(
            tokio::time::Instant::now() < deadline,
            "timed out waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test]
async fn every_job_is_run_and_submitted_once() {
    let mock = Mock::new(60);
    let url = serve(mock.clone()).await;
    let (stop, stopped) = oneshot::channel::<()>();
    let worker = tokio::spawn(run_with(
        config(&url, 2),
        seed_executor(Duration::from_millis(2)),
        async {
            let _ = stopped.await;
        },
    ));
    wait_until("every job done", || {
        mock.state.lock().unwrap().done.len() == 60
    })
    .await;
    stop.send(()).unwrap();
    let summary = worker.await.unwrap().expect("clean exit");
    let state = mock.state.lock().unwrap();
    assert_eq!(state.accepted.len(), 60, "no result accepted twice");
    assert_eq!(summary.submitted, 60);
    for (id, result) in &state.done {
        assert_eq!(result.fitness, (*id * 10) as f64);
    }
    assert!(state.released.is_empty());
}

#[tokio::test]
async fn stale_jobs_are_dropped_and_the_rest_of_their_batch_resubmitted() {
    let mut mock = Mock::new(40);
    mock.submit_delay = Duration::from_millis(30);
    mock.state.lock().unwrap().revoked = [3, 4, 17, 30].into_iter().collect();
    let url = serve(mock.clone()).await;
    let (stop, stopped) = oneshot::channel::<()>();
    let worker = tokio::spawn(run_with(
        config(&url, 2),
        seed_executor(Duration::ZERO),
        async {
            let _ = stopped.await;
        },
    ));
    wait_until("the other jobs done", || {
        mock.state.lock().unwrap().done.len() == 36
    })
    .await;
    stop.send(()).unwrap();
    let summary = worker.await.unwrap().expect("clean exit");
    let state = mock.state.lock().unwrap();
    assert!(state.rejected_batches >= 1);
    assert_eq!(state.accepted.len(), 36);
    for id in &state.revoked {
        assert!(
            !state.done.contains_key(id),
            "revoked job {id} was accepted"
        );
    }
    assert!(summary.dropped >= 4, "{summary:?}");
}

#[tokio::test]
async fn a_drained_worker_asks_for_no_more_jobs_until_it_has_submitted_what_it_holds() {
    // Every lease brings fewer jobs than asked: the server has none to spare.
    let mock = Mock::new(24);
    mock.state.lock().unwrap().lease_cap = Some(3);
    let url = serve(mock.clone()).await;
    let (stop, stopped) = oneshot::channel::<()>();
    let mut config = config(&url, 1);
    config.batch = Some(8);
    let worker = tokio::spawn(run_with(
        config,
        seed_executor(Duration::from_millis(20)),
        async {
            let _ = stopped.await;
        },
    ));
    wait_until("every job done", || {
        mock.state.lock().unwrap().done.len() == 24
    })
    .await;
    stop.send(()).unwrap();
    let summary = worker.await.unwrap().expect("clean exit");
    let state = mock.state.lock().unwrap();
    assert_eq!(summary.submitted, 24);
    // Not drained, the worker would ask every 10 ms while its three jobs run.
    assert_eq!(state.leases_while_holding, 0);
}

#[tokio::test]
async fn shutdown_hands_back_queued_jobs_and_submits_running_ones() {
    // Twelve fitness trials of one kind on one thread: it takes eight to run together
    // (`MAX_JOBS_PER_TAKE`), four stay queued.
    let mock = Mock::new(20);
    let url = serve(mock.clone()).await;
    let (stop, stopped) = oneshot::channel::<()>();
    let mut config = config(&url, 1);
    config.batch = Some(12);
    let worker = tokio::spawn(run_with(
        config,
        seed_executor(Duration::from_millis(100)),
        async {
            let _ = stopped.await;
        },
    ));
    wait_until("twelve jobs leased", || {
        mock.state.lock().unwrap().leased.len() == 12
    })
    .await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    stop.send(()).unwrap();
    let summary = worker.await.unwrap().expect("clean exit");
    let state = mock.state.lock().unwrap();
    assert_eq!(
        state.done.len(),
        8,
        "the running jobs are finished and submitted"
    );
    assert_eq!(state.released.len(), 4, "the queued jobs are handed back");
    assert!(state.leased.is_empty(), "nothing left leased");
    assert_eq!((summary.submitted, summary.released), (8, 4));
}

#[tokio::test]
async fn a_forgotten_worker_registers_again() {
    let mock = Mock::new(20);
    mock.state.lock().unwrap().forget_first_worker = true;
    let url = serve(mock.clone()).await;
    let (stop, stopped) = oneshot::channel::<()>();
    let worker = tokio::spawn(run_with(
        config(&url, 2),
        seed_executor(Duration::from_millis(1)),
        async {
            let _ = stopped.await;
        },
    ));
    wait_until("every job done", || {
        mock.state.lock().unwrap().done.len() == 20
    })
    .await;
    stop.send(()).unwrap();
    worker.await.unwrap().expect("clean exit");
    assert!(mock.state.lock().unwrap().registrations >= 2);
}

#[tokio::test]
async fn a_wrong_token_stops_the_worker_with_an_error() {
    let mock = Mock::new(5);
    let url = serve(mock.clone()).await;
    let mut config = config(&url, 1);
    config.client = ClientConfig::new(&url).with_token("wrong");
    let outcome = tokio::time::timeout(
        Duration::from_secs(20),
        run_with(
            config,
            seed_executor(Duration::ZERO),
            std::future::pending(),
        ),
    )
    .await
    .expect("the worker gives up at once");
    assert!(
        matches!(outcome, Err(WorkerError::Unauthenticated(_))),
        "{outcome:?}"
    );
    assert!(mock.state.lock().unwrap().done.is_empty());
}

#[tokio::test]
async fn a_server_that_is_not_there_yet_is_waited_for() {
    // Reserve a port, start the worker against it, and only then start the server there.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let address = listener.local_addr().expect("address");
    drop(listener);
    let url = format!("http://{address}");
    let (stop, stopped) = oneshot::channel::<()>();
    let worker = tokio::spawn(run_with(
        config(&url, 1),
        seed_executor(Duration::ZERO),
        async {
            let _ = stopped.await;
        },
    ));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let mock = Mock::new(5);
    let listener = tokio::net::TcpListener::bind(address)
        .await
        .expect("rebind");
    let served = mock.clone();
    tokio::spawn(async move {
        tonic::transport::Server::builder()
            .add_service(WorkerServiceServer::new(served))
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener))
            .await
            .expect("mock server runs");
    });
    wait_until("every job done", || {
        mock.state.lock().unwrap().done.len() == 5
    })
    .await;
    stop.send(()).unwrap();
    worker.await.unwrap().expect("clean exit");
}
