//! The client side of the evolve server's user service: the connection flags, one function per
//! gRPC call (each opens its own connection, 5 s connect timeout), and the translation of each
//! answer into what the commands use (a genome file, fitness points) or into a one-line error
//! that names the server; a connection that is wrong in a way the user can fix (a scheme the
//! server does not speak, a certificate the client cannot trust) fails with what to change (the
//! worker crate's `diagnose`). Connection flags (address, token, TLS) are the worker crate's
//! `ClientArgs`, shared by every client. Nothing here evaluates a genome or prints.

use std::future::Future;

use anyhow::{Context, anyhow, bail};
use clap::Args;
use evo::{Behaviour, GenomeFile, RunId};
use evolve_worker::connect::{ClientArgs, ClientConfig, ConnectError, UserClient};
use proto::v1 as pb;
use tonic::Code;

use crate::{
    plot::GenerationPoint,
    wire::{self, behaviour_from_proto, behaviour_to_proto},
};

/// Flags of `status`, `watch` and `runs list`.
#[derive(Debug, Args)]
pub struct ConnectionArgs {
    #[command(flatten)]
    pub client: ClientArgs,
}

/// A one-line error for a failed call `what` to `server`.
pub fn status_error(server: &str, what: &str, status: tonic::Status) -> anyhow::Error {
    match status.code() {
        Code::Unauthenticated => anyhow!(
            "the server at {server} refused {what}: UNAUTHENTICATED ({}); pass the right \
             --token, --token-file or EVOLVE_TOKEN",
            status.message()
        ),
        Code::PermissionDenied => {
            anyhow!(
                "the server at {server} refused {what}: PERMISSION_DENIED ({})",
                status.message()
            )
        }
        Code::Unavailable => anyhow!(
            "the server at {server} is unreachable ({what}): {}",
            status.message()
        ),
        code => anyhow!("{what} failed on {server}: {code:?}: {}", status.message()),
    }
}

/// A one-line error for a failed call `what` on `config`'s server: when the connection itself
/// failed because of something the user can fix, that and how; otherwise as [`status_error`].
pub async fn call_error(config: &ClientConfig, what: &str, status: tonic::Status) -> anyhow::Error {
    if let Some(problem) = config.diagnose_call(&status).await {
        return anyhow!(
            "cannot connect to the server at {}: {problem}",
            config.server
        );
    }
    status_error(&config.server, what, status)
}

/// The answer of a call `what`, or the error [`call_error`] makes of its failure.
async fn answer<T>(
    config: &ClientConfig,
    what: &str,
    call: impl Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> anyhow::Result<T> {
    match call.await {
        Ok(response) => Ok(response.into_inner()),
        Err(status) => Err(call_error(config, what, status).await),
    }
}

/// A runtime for one command (the CLI makes a handful of calls; one thread is enough).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// Opens an authenticated user-service client (fails after the 5 s connect timeout when the
/// server cannot be reached, with a message that names it and the root cause only).
pub async fn connect(config: &ClientConfig) -> anyhow::Result<UserClient> {
    match config.user_client().await {
        Ok(client) => Ok(client),
        Err(ConnectError::Connect { url, source }) => {
            let mut root: &dyn std::error::Error = &source;
            while let Some(next) = root.source() {
                root = next;
            }
            Err(anyhow!("cannot connect to the server at {url}: {root}"))
        }
        Err(ConnectError::Refused { url, problem }) => {
            Err(anyhow!("cannot connect to the server at {url}: {problem}"))
        }
        Err(error) => Err(error.into()),
    }
}

/// The client configuration the connection flags describe.
pub fn client_config(args: &ClientArgs) -> anyhow::Result<ClientConfig> {
    Ok(args.to_config()?)
}

/// The best genome so far of the newest run of `behaviour` (or of run `run`), as a genome file;
/// `Ok(None)` when the server has none yet (NOT_FOUND).
pub async fn fetch_best(
    config: &ClientConfig,
    behaviour: Behaviour,
    run: Option<RunId>,
) -> anyhow::Result<Option<GenomeFile>> {
    let mut client = connect(config).await?;
    let request = pb::GetBestGenomeRequest {
        behaviour: behaviour_to_proto(behaviour) as i32,
        run_id: wire::run_id_to_proto(run),
    };
    let genome = match client.get_best_genome(request).await {
        Ok(response) => response.into_inner(),
        Err(status) if status.code() == Code::NotFound => return Ok(None),
        Err(status) => return Err(call_error(config, "GetBestGenome", status).await),
    };
    let found = behaviour_from_proto(genome.behaviour).unwrap_or(behaviour);
    if found != behaviour {
        bail!(
            "the server at {} answered a {found} genome to a request for {behaviour}",
            config.server
        );
    }
    let note = format!("best genome fetched from {}", config.server);
    let file = wire::genome_file(genome, behaviour, note);
    file.validate(&format!("the genome from {}", config.server))?;
    Ok(Some(file))
}

/// The server's runs, live workers and evaluation rate (GetStatus).
pub async fn server_status(config: &ClientConfig) -> anyhow::Result<pb::GetStatusResponse> {
    let mut client = connect(config).await?;
    answer(
        config,
        "GetStatus",
        client.get_status(pb::GetStatusRequest {}),
    )
    .await
}

/// Creates a run (CreateRun) and returns it as the server stored it.
pub async fn create_run(
    config: &ClientConfig,
    request: pb::CreateRunRequest,
) -> anyhow::Result<pb::Run> {
    let mut client = connect(config).await?;
    answer(config, "CreateRun", client.create_run(request)).await
}

/// Every run on the server.
pub async fn list_runs(config: &ClientConfig) -> anyhow::Result<Vec<pb::Run>> {
    let mut client = connect(config).await?;
    Ok(
        answer(config, "ListRuns", client.list_runs(pb::ListRunsRequest {}))
            .await?
            .runs,
    )
}

/// Every run on the server and the progress stream that follows them (ListRuns, then
/// WatchProgress on the same connection).
pub async fn watch_progress(
    config: &ClientConfig,
) -> anyhow::Result<(Vec<pb::Run>, tonic::Streaming<pb::ProgressEvent>)> {
    let mut client = connect(config).await?;
    let runs = answer(config, "ListRuns", client.list_runs(pb::ListRunsRequest {}))
        .await?
        .runs;
    let stream = answer(
        config,
        "WatchProgress",
        client.watch_progress(pb::WatchProgressRequest {}),
    )
    .await?;
    Ok((runs, stream))
}

/// How long a broken progress stream is tried again before its error is reported.
const REOPEN_PATIENCE: std::time::Duration = std::time::Duration::from_secs(30);

/// The coordinator's progress stream ([`watch_progress`]), opened again when its connection
/// breaks (a coordinator restarted, a connection reset), for up to 30 s.
pub struct ProgressFeed {
    config: ClientConfig,
    stream: tonic::Streaming<pb::ProgressEvent>,
}

/// What [`ProgressFeed::next`] gives.
pub enum Progress {
    /// The stream's next event.
    Event(Box<pb::ProgressEvent>),
    /// The stream broke and was opened again: every run as it is now (the events in between are
    /// not sent again).
    Reopened(Vec<pb::Run>),
    /// The coordinator ended the stream (it is shutting down).
    Closed,
}

impl ProgressFeed {
    /// Every run as it is now, and the stream of what changes.
    pub async fn open(config: &ClientConfig) -> anyhow::Result<(Vec<pb::Run>, Self)> {
        let (runs, stream) = watch_progress(config).await?;
        let feed = Self {
            config: config.clone(),
            stream,
        };
        Ok((runs, feed))
    }

    /// The next event; after a broken connection, the runs once the stream is open again. An
    /// error that is not a broken connection (a token refused) is reported at once.
    pub async fn next(&mut self) -> anyhow::Result<Progress> {
        let broken = match self.stream.message().await {
            Ok(Some(event)) => return Ok(Progress::Event(Box::new(event))),
            Ok(None) => return Ok(Progress::Closed),
            Err(status) if broken_connection(&status) => status,
            Err(status) => return Err(call_error(&self.config, "WatchProgress", status).await),
        };
        tracing::warn!(
            "the progress stream from {} broke ({:?}: {}); opening it again",
            self.config.server,
            broken.code(),
            broken.message()
        );
        let deadline = tokio::time::Instant::now() + REOPEN_PATIENCE;
        loop {
            tokio::time::sleep(std::time::Duration::from_millis(250)).await;
            match watch_progress(&self.config).await {
                Ok((runs, stream)) => {
                    self.stream = stream;
                    return Ok(Progress::Reopened(runs));
                }
                Err(error) if tokio::time::Instant::now() >= deadline => {
                    return Err(error.context(format!(
                        "the progress stream broke ({}) and could not be opened again within {} s",
                        broken.message(),
                        REOPEN_PATIENCE.as_secs()
                    )));
                }
                Err(_) => {}
            }
        }
    }
}

/// Whether a failed stream is a broken connection (worth opening again) rather than a refusal.
fn broken_connection(status: &tonic::Status) -> bool {
    matches!(
        status.code(),
        Code::Unavailable | Code::Unknown | Code::Internal | Code::Cancelled
    )
}

/// Run `run_id`'s history (with every genome it evaluated when `include_genomes`, gathered page
/// by page so that no reply passes the message limit); an unknown run is a message naming the
/// server.
pub async fn run_history(
    config: &ClientConfig,
    run_id: RunId,
    include_genomes: bool,
) -> anyhow::Result<pb::RunHistory> {
    let mut client = connect(config).await?;
    let mut request = pb::GetRunHistoryRequest {
        run_id: run_id.0,
        include_genomes,
        ..Default::default()
    };
    let mut history: Option<pb::RunHistory> = None;
    loop {
        let page = match client.get_run_history(request).await {
            Ok(response) => response.into_inner(),
            Err(status) if status.code() == Code::NotFound => {
                return Err(anyhow!("no run {run_id} on {}", config.server));
            }
            Err(status) => return Err(call_error(config, "GetRunHistory", status).await),
        };
        let next = page.next_genome_offset;
        match &mut history {
            None => history = Some(page),
            Some(history) => history.genomes.extend(page.genomes),
        }
        match next {
            Some(offset) if offset > request.genome_offset => request.genome_offset = offset,
            Some(offset) => {
                return Err(anyhow!(
                    "{} sent a page of run {run_id}'s genomes that does not move on (offset \
                     {offset} after {})",
                    config.server,
                    request.genome_offset
                ));
            }
            None => break,
        }
    }
    let mut history = history.unwrap_or_default();
    history.next_genome_offset = None;
    Ok(history)
}

/// Run `run_id` and the stream of its individuals (ExportRun; the run comes in the first page,
/// read here); an unknown run is a message naming the server.
pub async fn export_run(
    config: &ClientConfig,
    run_id: RunId,
    include_weights: bool,
) -> anyhow::Result<(pb::Run, tonic::Streaming<pb::ExportPage>)> {
    let mut client = connect(config).await?;
    let request = pb::ExportRunRequest {
        run_id: run_id.0,
        include_weights,
    };
    let mut stream = match client.export_run(request).await {
        Ok(response) => response.into_inner(),
        Err(status) if status.code() == Code::NotFound => {
            return Err(anyhow!("no run {run_id} on {}", config.server));
        }
        Err(status) => return Err(call_error(config, "ExportRun", status).await),
    };
    let first = match stream.message().await {
        Ok(Some(first)) => first,
        Ok(None) => bail!(
            "{} ended the export of run {run_id} before sending it",
            config.server
        ),
        Err(status) => return Err(call_error(config, "ExportRun", status).await),
    };
    let run = first.run.ok_or_else(|| {
        anyhow!(
            "{} began the export of run {run_id} without the run",
            config.server
        )
    })?;
    Ok((run, stream))
}

/// Best and mean fitness per generation of run `run_id`, with the run itself.
pub async fn fitness_history(
    config: &ClientConfig,
    run_id: RunId,
) -> anyhow::Result<(pb::Run, Vec<GenerationPoint>)> {
    let history = run_history(config, run_id, false).await?;
    let points = history
        .generations
        .iter()
        .map(wire::generation_point)
        .collect();
    Ok((history.run.unwrap_or_default(), points))
}
