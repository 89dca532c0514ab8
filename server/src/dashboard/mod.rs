//! The read-only web dashboard `evolve-server start --http-listen ADDR` serves: the runs table,
//! each run's fitness curve, a generation's individuals and a genome's page with its weights
//! and an animated replay of one of its trials.
//!
//! The page is plain HTML, CSS and JavaScript drawn on SVG and a canvas, embedded in the binary
//! (`assets/`, no network). Its data come from the user service called in-process
//! (`GetStatus`, `GetRunHistory`) and, live, from the same progress stream `WatchProgress`
//! serves, relayed as server-sent events (`/api/events`): the table and the curves grow from
//! those events, never by reading whole histories again. Replays are runs of a stored trial by a
//! worker ([`replays`]): the coordinator still simulates nothing.
//!
//! With a server token every `/api` route needs it, as `authorization: Bearer <token>` or as the
//! HTTP-only session cookie `/login` sets for the right token; without either the page shows
//! only its login form. Not the place for anything that writes: no route changes a run.

pub mod replays;
pub mod views;

use std::{convert::Infallible, sync::Arc, time::Duration};

use axum::{
    Form, Json, Router,
    extract::{Path, Query, State},
    http::{HeaderMap, HeaderValue, StatusCode, header},
    middleware::{self, Next},
    response::{
        IntoResponse, Redirect, Response,
        sse::{Event, KeepAlive, Sse},
    },
    routing::{get, post},
};
use evo::GenomeId;
use proto::v1::{self as pb, user_service_server::UserService};
use rand::Rng;
use serde::Deserialize;
use tokio::{net::TcpListener, sync::mpsc, sync::watch};
use tokio_stream::{StreamExt, wrappers::ReceiverStream};
use tonic::{Code, Request, Status};

use self::replays::{ReplayState, Replays};
use crate::service::{Shared, UserApi};

/// The session cookie's name.
pub const SESSION_COOKIE: &str = "evolve_session";
/// How often the live feed sends the workers and the evaluation rate.
const RATES_INTERVAL: Duration = Duration::from_secs(2);
/// How long a replay request waits for its trace before answering "pending".
const REPLAY_WAIT: Duration = Duration::from_secs(20);

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// Who may read: the token (none = everyone) and the session this process hands out for it.
#[derive(Clone, Debug)]
#[doc(hidden)]
pub struct Access {
    bearer: Option<String>,
    token: Option<String>,
    /// The session cookie's value this process hands out.
    pub session: String,
}

impl Access {
    /// Access for `token` (none: everyone), with a fresh session.
    pub fn new(token: Option<String>) -> Access {
        let mut bytes = [0u8; 32];
        rand::rng().fill(&mut bytes);
        Access {
            bearer: token.as_ref().map(|t| format!("Bearer {t}")),
            token,
            session: bytes.iter().map(|b| format!("{b:02x}")).collect(),
        }
    }

    /// Whether the request carries the token or this process's session cookie.
    pub fn admits(&self, headers: &HeaderMap) -> bool {
        let Some(bearer) = &self.bearer else {
            return true;
        };
        if let Some(value) = headers.get(header::AUTHORIZATION) {
            return constant_time_eq(value.as_bytes(), bearer.as_bytes());
        }
        headers
            .get_all(header::COOKIE)
            .iter()
            .filter_map(|value| value.to_str().ok())
            .flat_map(|value| value.split(';'))
            .filter_map(|pair| pair.trim().split_once('='))
            .any(|(name, value)| {
                name == SESSION_COOKIE
                    && constant_time_eq(value.as_bytes(), self.session.as_bytes())
            })
    }
}

/// Compares in time independent of where the first difference is.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// What every handler shares.
#[derive(Clone)]
struct Dashboard {
    users: UserApi,
    replays: Arc<Replays>,
    access: Arc<Access>,
}

/// Serves the dashboard on `listener` until `stopping` turns true.
pub async fn serve(
    listener: TcpListener,
    shared: Arc<Shared>,
    replays: Arc<Replays>,
    token: Option<String>,
    mut stopping: watch::Receiver<bool>,
) -> std::io::Result<()> {
    let state = Dashboard {
        users: UserApi(shared),
        replays,
        access: Arc::new(Access::new(token)),
    };
    let api = Router::new()
        .route("/api/status", get(status))
        .route("/api/events", get(events))
        .route("/api/runs/{run_id}/history", get(history))
        .route(
            "/api/runs/{run_id}/generations/{generation}",
            get(generation),
        )
        .route("/api/runs/{run_id}/genomes/{genome_id}", get(genome))
        .route("/api/runs/{run_id}/genomes/{genome_id}/replay", get(replay))
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            require_access,
        ));
    let router = Router::new()
        .route(
            "/",
            get(|| async { page(INDEX_HTML, "text/html; charset=utf-8") }),
        )
        .route(
            "/assets/app.js",
            get(|| async { page(APP_JS, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/assets/style.css",
            get(|| async { page(STYLE_CSS, "text/css; charset=utf-8") }),
        )
        .route("/api/session", get(session))
        .route("/login", post(login))
        .route("/logout", post(logout))
        .merge(api)
        .with_state(state);
    tracing::info!(
        "dashboard on http://{}",
        listener
            .local_addr()
            .map_or_else(|_| "?".to_owned(), |a| a.to_string())
    );
    axum::serve(listener, router)
        .with_graceful_shutdown(async move {
            let _ = stopping.wait_for(|stop| *stop).await;
        })
        .await
}

/// An embedded asset, with headers that keep the page to its own origin.
fn page(body: &'static str, content_type: &'static str) -> Response {
    let mut response = body.into_response();
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; \
             frame-ancestors 'none'",
        ),
    );
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    response
}

/// An error as the page reads it: a status and `{"error": message}`.
struct ApiError(StatusCode, String);

impl From<Status> for ApiError {
    fn from(status: Status) -> ApiError {
        let code = match status.code() {
            Code::NotFound => StatusCode::NOT_FOUND,
            Code::InvalidArgument => StatusCode::BAD_REQUEST,
            Code::Unauthenticated => StatusCode::UNAUTHORIZED,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        };
        ApiError(code, status.message().to_owned())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.0, Json(serde_json::json!({ "error": self.1 }))).into_response()
    }
}

type ApiResult<T> = Result<T, ApiError>;

async fn require_access(
    State(state): State<Dashboard>,
    headers: HeaderMap,
    request: axum::extract::Request,
    next: Next,
) -> Response {
    if !state.access.admits(&headers) {
        return ApiError(
            StatusCode::UNAUTHORIZED,
            "this server needs its token: log in, or send `authorization: Bearer <token>`"
                .to_owned(),
        )
        .into_response();
    }
    let mut response = next.run(request).await;
    response
        .headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    response
}

/// Whether this request may read, and whether a token is needed at all (no token needed to ask).
async fn session(State(state): State<Dashboard>, headers: HeaderMap) -> Response {
    let body = serde_json::json!({
        "token_required": state.access.token.is_some(),
        "authenticated": state.access.admits(&headers),
    });
    let mut response = Json(body).into_response();
    response
        .headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    response
}

#[derive(Deserialize)]
struct LoginForm {
    token: String,
}

/// The login form's target: the right token gets the session cookie; either way back to the
/// page (`/?denied` for a wrong one).
async fn login(State(state): State<Dashboard>, Form(form): Form<LoginForm>) -> Response {
    let right = match &state.access.token {
        None => true,
        Some(token) => constant_time_eq(form.token.trim().as_bytes(), token.as_bytes()),
    };
    if !right {
        return Redirect::to("/?denied").into_response();
    }
    let cookie = format!(
        "{SESSION_COOKIE}={}; HttpOnly; SameSite=Strict; Path=/",
        state.access.session
    );
    let mut response = Redirect::to("/").into_response();
    if let Ok(value) = HeaderValue::from_str(&cookie) {
        response.headers_mut().insert(header::SET_COOKIE, value);
    }
    response
}

async fn logout() -> Response {
    let mut response = Redirect::to("/").into_response();
    response.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("evolve_session=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    response
}

async fn status_of(users: &UserApi) -> ApiResult<pb::GetStatusResponse> {
    Ok(users
        .get_status(Request::new(pb::GetStatusRequest {}))
        .await?
        .into_inner())
}

async fn history_of(users: &UserApi, run_id: i64, genomes: bool) -> ApiResult<pb::RunHistory> {
    Ok(users
        .get_run_history(Request::new(pb::GetRunHistoryRequest {
            run_id,
            include_genomes: genomes,
            ..Default::default()
        }))
        .await?
        .into_inner())
}

async fn status(State(state): State<Dashboard>) -> ApiResult<Json<views::StatusView>> {
    Ok(Json(views::status(&status_of(&state.users).await?)))
}

async fn history(
    State(state): State<Dashboard>,
    Path(run_id): Path<i64>,
) -> ApiResult<Json<views::HistoryView>> {
    Ok(Json(views::history(
        &history_of(&state.users, run_id, false).await?,
    )))
}

async fn generation(
    State(state): State<Dashboard>,
    Path((run_id, generation)): Path<(i64, u32)>,
) -> ApiResult<Json<views::GenerationGenomesView>> {
    let history = history_of(&state.users, run_id, true).await?;
    let mut genomes: Vec<views::GenomeView> = history
        .genomes
        .iter()
        .filter(|g| g.generation == generation)
        .map(|g| views::genome(g, false))
        .collect();
    if genomes.is_empty() {
        return Err(ApiError(
            StatusCode::NOT_FOUND,
            format!("run {run_id} has no genomes in generation {generation}"),
        ));
    }
    genomes.sort_by(|a, b| {
        b.fitness
            .unwrap_or(f64::NEG_INFINITY)
            .total_cmp(&a.fitness.unwrap_or(f64::NEG_INFINITY))
            .then(a.index.cmp(&b.index))
    });
    Ok(Json(views::GenerationGenomesView {
        run: views::history(&history).run,
        generation,
        genomes,
    }))
}

async fn genome(
    State(state): State<Dashboard>,
    Path((run_id, genome_id)): Path<(i64, i64)>,
) -> ApiResult<Json<views::GenomePageView>> {
    let history = history_of(&state.users, run_id, true).await?;
    let genome = history
        .genomes
        .iter()
        .find(|g| g.genome_id == genome_id)
        .ok_or_else(|| {
            ApiError(
                StatusCode::NOT_FOUND,
                format!("run {run_id} has no genome {genome_id}"),
            )
        })?;
    Ok(Json(views::GenomePageView {
        run: views::history(&history).run,
        genome: views::genome(genome, true),
    }))
}

#[derive(Deserialize)]
struct ReplayQuery {
    #[serde(default)]
    trial: u32,
}

/// The trace of a trial of a genome: queued for a worker the first time, then waited for up to
/// [`REPLAY_WAIT`]; `202 {"pending": true}` while no worker has sent it.
async fn replay(
    State(state): State<Dashboard>,
    Path((run_id, genome_id)): Path<(i64, i64)>,
    Query(query): Query<ReplayQuery>,
) -> ApiResult<Response> {
    let key = (GenomeId(genome_id), query.trial);
    let store = &state.users.0.store;
    let job = store
        .trial_job(GenomeId(genome_id), query.trial)
        .await
        .map_err(Status::from)?
        .ok_or_else(|| {
            ApiError(
                StatusCode::NOT_FOUND,
                format!(
                    "genome {genome_id} of run {run_id} has no trial {}",
                    query.trial
                ),
            )
        })?;
    let mut current = state.replays.request(key, move || job);
    if matches!(current, ReplayState::Pending) {
        current = state
            .replays
            .wait(key, REPLAY_WAIT)
            .await
            .unwrap_or(ReplayState::Pending);
    }
    Ok(match current {
        ReplayState::Pending => (
            StatusCode::ACCEPTED,
            Json(serde_json::json!({ "pending": true })),
        )
            .into_response(),
        ReplayState::Ready(trace) => (
            [(header::CONTENT_TYPE, "application/json")],
            trace.as_ref().clone(),
        )
            .into_response(),
        ReplayState::Failed(reason) => {
            return Err(ApiError(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("the replay could not be run: {reason}"),
            ));
        }
    })
}

/// The live feed: a `run` event for every progress event of `WatchProgress` (the snapshot
/// first), and a `rates` event (workers, evaluations per second, each run's activity) every
/// [`RATES_INTERVAL`].
async fn events(State(state): State<Dashboard>) -> ApiResult<impl IntoResponse> {
    let mut progress = state
        .users
        .watch_progress(Request::new(pb::WatchProgressRequest {}))
        .await?
        .into_inner();
    let (sender, receiver) = mpsc::channel::<Result<Event, Infallible>>(64);
    let users = state.users.clone();
    tokio::spawn(async move {
        let mut ticker = tokio::time::interval(RATES_INTERVAL);
        ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let event = tokio::select! {
                next = progress.next() => match next {
                    Some(Ok(event)) => match event.run {
                        Some(run) => Event::default().event("run").json_data(views::run(&run)),
                        None => continue,
                    },
                    _ => break,
                },
                _ = ticker.tick() => match status_of(&users).await {
                    Ok(status) => Event::default().event("rates").json_data(views::rates(&status)),
                    Err(_) => continue,
                },
                _ = sender.closed() => break,
            };
            let Ok(event) = event else { continue };
            if sender.send(Ok(event)).await.is_err() {
                break;
            }
        }
    });
    Ok(Sse::new(ReceiverStream::new(receiver)).keep_alive(KeepAlive::default()))
}
