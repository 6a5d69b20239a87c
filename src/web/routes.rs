//! The dashboard's router: the embedded page, the REST reads and the WebSocket stream.

use std::io;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Path, Query, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{delete, get, post};
use axum::{Json, Router};
use crossbeam_channel::{Sender, TrySendError};
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::sync::{oneshot, watch};

use super::downloads;
use super::security::{admit, check_origin, presented_token, Admission, HostPolicy, WebToken};
use super::series_cache::{SeriesCache, SeriesKey, SERIES_CACHE};
use super::tickets::{presented_ticket, ticket_may_open, Tickets, TICKET_LIFETIME};
use crate::protocol::{Command, CommandName, ProtocolError, Request as ProtocolRequest};
use crate::server::{serve_connection, CommandRequest, Hub, Role, ServeOptions};
use crate::server::{set_send_buffer, CLIENT_SEND_BUFFER_BYTES};
use crate::signal::SignalSettings;
use crate::store::Store;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const ASSESS_JS: &str = include_str!("assets/assess.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// The page may load only its own files and talk only to its own host.
const CONTENT_SECURITY_POLICY: &str = "default-src 'self'; img-src 'self' data:; \
     connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

/// A WebSocket message from a page beyond this is refused by the WebSocket layer (the
/// socket's own limit, 64 KiB a request, applies after it).
const MAX_WS_MESSAGE_BYTES: usize = 256 * 1024;

/// What a report is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportOf {
    /// `sesc report SESSION_ID`
    Session(i64),
    /// `sesc report --assessment ID`: the assessment's recording over its own time range.
    Assessment(i64),
}

/// Makes a session's or an assessment's HTML report (`sesc report`'s code, handed in by the
/// command that runs the daemon: the report lives in the binary). Err is the message to show.
pub type ReportFn = Arc<dyn Fn(ReportOf) -> Result<String, String> + Send + Sync>;

/// Points of a session's series at most: about one per pixel of a laptop's plot.
pub const SERIES_MAX_POINTS: usize = 1200;

/// The report is a self-contained page of its own (inline style and SVG): it may be framed by
/// the dashboard, and loads nothing.
const REPORT_CONTENT_SECURITY_POLICY: &str = "default-src 'none'; style-src 'unsafe-inline'; \
     img-src data:; frame-ancestors 'self'; base-uri 'none'; form-action 'none'";

/// What every handler shares.
#[derive(Clone)]
pub struct WebState {
    pub hub: Arc<Hub>,
    pub commands: Sender<CommandRequest>,
    /// The socket server's options, with the dashboard's token as the `auth` token.
    pub options: Arc<ServeOptions>,
    pub token: Option<WebToken>,
    pub hosts: HostPolicy,
    /// The store, opened read-only per request.
    pub store_path: PathBuf,
    pub shutdown: watch::Receiver<bool>,
    /// WebSockets open now (at most `options.max_clients`).
    pub streams_open: Arc<AtomicUsize>,
    /// The daemon's signal settings: a session's series is filtered as its live path was.
    pub signal: SignalSettings,
    /// None: `/api/v1/sessions/{id}/report` answers 501.
    pub report: Option<ReportFn>,
    /// The single-use tickets the page opens a report or the WebSocket with (`tickets.rs`).
    pub tickets: Arc<Tickets>,
}

/// Serves the dashboard on `listener` until `shutdown` becomes true.
pub async fn serve(listener: std::net::TcpListener, state: WebState) -> io::Result<()> {
    use axum::serve::ListenerExt;
    listener.set_nonblocking(true)?;
    // As on the socket: little kept in the kernel for a slow page, so that what does not fit
    // waits in its hub queue, where the oldest are dropped (and the page told), instead of the
    // page reading ever older messages out of megabytes of TCP buffer.
    let listener = tokio::net::TcpListener::from_std(listener)?.tap_io(|tcp| {
        if let Err(e) = set_send_buffer(tcp, CLIENT_SEND_BUFFER_BYTES) {
            tracing::debug!("web: cannot set a client's send buffer: {e}");
        }
    });
    let mut shutdown = state.shutdown.clone();
    let app = router(state);
    axum::serve(
        listener,
        app.into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(async move {
        let _ = shutdown.wait_for(|stop| *stop).await;
    })
    .await
}

/// The routes, behind the Host/Origin/token guard.
pub fn router(state: WebState) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { asset("text/html; charset=utf-8", INDEX_HTML) }),
        )
        .route(
            "/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/assess.js",
            get(|| async { asset("text/javascript; charset=utf-8", ASSESS_JS) }),
        )
        .route(
            "/style.css",
            get(|| async { asset("text/css; charset=utf-8", STYLE_CSS) }),
        )
        .route("/api/v1/status", get(status))
        .route("/api/v1/tickets", post(issue_ticket))
        .route("/api/v1/stream", get(stream))
        .route("/api/v1/subjects", get(subjects).post(create_subject))
        .route("/api/v1/subjects/{id}", delete(delete_subject))
        .route(
            "/api/v1/subjects/{id}/identifications",
            get(identifications),
        )
        .route("/api/v1/subjects/{id}/profile", get(profile))
        .route("/api/v1/subjects/{id}/assessments", get(assessments))
        .route("/api/v1/assessments/kinds", get(assessment_kinds))
        .route("/api/v1/assessments/{id}/report", get(assessment_report))
        .route("/api/v1/sessions", get(sessions))
        .route("/api/v1/sessions/{id}/series", get(session_series))
        .route("/api/v1/sessions/{id}/report", get(session_report))
        .route(
            "/api/v1/sessions/{id}/ticks.csv",
            get(downloads::session_csv),
        )
        .route(
            "/api/v1/sessions/{id}/ticks.c3d",
            get(downloads::session_c3d),
        )
        .route(
            "/api/v1/assessments/{id}/ticks.csv",
            get(downloads::assessment_csv),
        )
        .route(
            "/api/v1/assessments/{id}/ticks.c3d",
            get(downloads::assessment_c3d),
        )
        .fallback(|| async { error(StatusCode::NOT_FOUND, "not_found", "no such page") })
        .layer(middleware::from_fn_with_state(state.clone(), guard))
        .with_state(state)
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

/// A JSON error body, `{"error":{"code":…,"message":…}}` like a socket reply's.
pub(super) fn error(status: StatusCode, code: &str, message: impl Into<String>) -> Response {
    let body = json!({ "error": ProtocolError::new(code, message) });
    (status, Json(body)).into_response()
}

/// Host on every request, Origin where a browser sent one, the token on the API; the role
/// the token gives goes to the handlers as an extension.
async fn guard(State(state): State<WebState>, mut request: Request, next: Next) -> Response {
    let headers = request.headers();
    let text = |name: header::HeaderName| headers.get(name).and_then(|v| v.to_str().ok());
    let host = text(header::HOST).map(str::to_string);
    if let Err(why) = state.hosts.check_host(host.as_deref()) {
        tracing::warn!("web: refused: {why}");
        return error(StatusCode::FORBIDDEN, "forbidden", why);
    }
    let host = host.unwrap_or_default();
    if let Err(why) = check_origin(text(header::ORIGIN), &host) {
        tracing::warn!("web: refused: {why}");
        return error(StatusCode::FORBIDDEN, "forbidden", why);
    }
    let api = request.uri().path().starts_with("/api/");
    let presented = presented_token(text(header::AUTHORIZATION), request.uri().query());
    let ticket = presented_ticket(request.uri().query()).map(|t| {
        state
            .tickets
            .redeem(t, request.uri().path(), std::time::Instant::now())
    });
    let role = match admit(state.token.as_ref(), presented.as_deref()) {
        Admission::Allowed(role) => role,
        // A ticket opens its one path, read-only (the WebSocket then sends `auth`).
        Admission::Unauthorized if ticket == Some(true) => Role::ReadOnly,
        Admission::Unauthorized if api && ticket == Some(false) => {
            return error(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "this address's ticket is spent or expired (a ticket opens one address once, \
                 within a minute): open it again from the dashboard",
            );
        }
        Admission::Unauthorized if api => {
            let why = if presented.is_some() {
                "not the dashboard's token"
            } else {
                "this dashboard needs its token (Authorization: Bearer …, or ?token=… on the \
                 WebSocket; the page takes it from its address: /#token=…)"
            };
            return error(StatusCode::UNAUTHORIZED, "unauthorized", why);
        }
        // The page itself holds no data: it loads, then asks for the token.
        Admission::Unauthorized => Role::ReadOnly,
    };
    request.extensions_mut().insert(role);
    let mut response = next.run(request).await;
    let h = response.headers_mut();
    h.entry(header::CONTENT_SECURITY_POLICY)
        .or_insert(HeaderValue::from_static(CONTENT_SECURITY_POLICY));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    if api {
        h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    }
    response
}

/// `GET /api/v1/status`: the pipeline's answer to `status`, as `sesc ctl status` prints it.
async fn status(State(state): State<WebState>) -> Response {
    run_command(&state, Command::Status).await
}

/// A request's body as the socket would take it, `cmd` added: the same checks and the same
/// error messages, naming the field.
fn command_from_body(name: CommandName, mut body: Value) -> Result<Command, Response> {
    let Some(obj) = body.as_object_mut() else {
        return Err(error(
            StatusCode::BAD_REQUEST,
            "bad_request",
            format!("{}: the body is a JSON object", name.name()),
        ));
    };
    obj.insert("cmd".into(), Value::from(name.name()));
    let line = body.to_string();
    match crate::protocol::parse_request(&line).1 {
        Ok(ProtocolRequest::Command(c)) => Ok(c),
        Ok(_) => Err(error(
            StatusCode::BAD_REQUEST,
            "bad_request",
            "not a command",
        )),
        Err(e) => Err(error(StatusCode::BAD_REQUEST, &e.code, e.message)),
    }
}

/// `POST /api/v1/tickets` with `{"path": P}`, the token in the header: a single-use ticket
/// for P (a report or the WebSocket), so that the page opens P as `P?ticket=…` and the token
/// never appears in an address.
async fn issue_ticket(
    State(state): State<WebState>,
    axum::Extension(role): axum::Extension<Role>,
    body: axum::body::Bytes,
) -> Response {
    if state.token.is_none() {
        return error(
            StatusCode::BAD_REQUEST,
            "bad_request",
            "tickets: this dashboard has no token, so its addresses need no ticket",
        );
    }
    if role != Role::Control {
        return error(
            StatusCode::FORBIDDEN,
            "forbidden",
            "tickets: a ticket is given for the dashboard's token (Authorization: Bearer …)",
        );
    }
    let path = serde_json::from_slice::<Value>(&body)
        .ok()
        .and_then(|v| v.get("path").and_then(Value::as_str).map(str::to_string));
    let Some(path) = path else {
        return error(
            StatusCode::BAD_REQUEST,
            "bad_request",
            "tickets: the body is {\"path\": \"/api/v1/…\"}",
        );
    };
    if !ticket_may_open(&path) {
        return error(
            StatusCode::BAD_REQUEST,
            "bad_argument",
            format!(
                "tickets: path {path:?}: a ticket opens /api/v1/stream, or a session's or an \
                 assessment's report or ticks (/api/v1/sessions/{{id}}/report, …/ticks.csv, \
                 …/ticks.c3d; the same under /api/v1/assessments/{{id}}/)"
            ),
        );
    }
    let ticket = state.tickets.issue(&path, std::time::Instant::now());
    Json(json!({
        "ticket": ticket,
        "path": path,
        "expires_in_s": TICKET_LIFETIME.as_secs(),
    }))
    .into_response()
}

/// Only a request with the dashboard's token may change the store.
fn needs_control(role: Role, what: &str) -> Result<(), Response> {
    match role {
        Role::Control => Ok(()),
        Role::ReadOnly => Err(error(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!("{what} changes the store: it needs the dashboard's token"),
        )),
    }
}

/// `POST /api/v1/subjects` with `{"subject": ID, "height_m"?, "mass_kg"?, "sex"?}`:
/// `create_subject`.
async fn create_subject(
    State(state): State<WebState>,
    axum::Extension(role): axum::Extension<Role>,
    body: axum::body::Bytes,
) -> Response {
    if let Err(r) = needs_control(role, "create_subject") {
        return r;
    }
    let body: Value = match serde_json::from_slice(&body) {
        Ok(v) => v,
        Err(e) => {
            return error(
                StatusCode::BAD_REQUEST,
                "bad_request",
                format!("create_subject: the body is not JSON: {e}"),
            )
        }
    };
    match command_from_body(CommandName::CreateSubject, body) {
        Ok(c) => run_command(&state, c).await,
        Err(r) => r,
    }
}

/// `DELETE /api/v1/subjects/{id}`: `delete_subject` (the page asks twice before).
async fn delete_subject(
    State(state): State<WebState>,
    axum::Extension(role): axum::Extension<Role>,
    Path(id): Path<String>,
) -> Response {
    if let Err(r) = needs_control(role, "delete_subject") {
        return r;
    }
    match command_from_body(CommandName::DeleteSubject, json!({ "subject": id })) {
        Ok(c) => run_command(&state, c).await,
        Err(r) => r,
    }
}

/// A command for the pipeline; its reply as JSON, its refusal as an error with a status that
/// says whose fault it is.
async fn run_command(state: &WebState, command: Command) -> Response {
    let (tx, rx) = oneshot::channel();
    let request = CommandRequest { command, reply: tx };
    match state.commands.try_send(request) {
        Err(TrySendError::Full(_)) => {
            return error(
                StatusCode::SERVICE_UNAVAILABLE,
                "busy",
                "the pipeline has too many commands waiting",
            )
        }
        Err(TrySendError::Disconnected(_)) => {
            return error(
                StatusCode::SERVICE_UNAVAILABLE,
                "internal",
                "the pipeline is not running",
            )
        }
        Ok(()) => {}
    }
    match tokio::time::timeout(state.options.command_timeout, rx).await {
        Ok(Ok(Ok(result))) => Json(result).into_response(),
        Ok(Ok(Err(e))) => {
            let status = match e.code.as_str() {
                "bad_argument" | "bad_request" => StatusCode::BAD_REQUEST,
                "wrong_state" => StatusCode::CONFLICT,
                _ => StatusCode::SERVICE_UNAVAILABLE,
            };
            error(status, &e.code, e.message)
        }
        Ok(Err(_)) => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "internal",
            "the pipeline dropped the command",
        ),
        Err(_) => error(
            StatusCode::GATEWAY_TIMEOUT,
            "timeout",
            "the pipeline did not answer in time",
        ),
    }
}

/// Runs `read` on the store opened read-only, off the runtime's threads.
async fn with_store<F>(state: &WebState, read: F) -> Response
where
    F: FnOnce(&Store) -> Result<Value, crate::store::StoreError> + Send + 'static,
{
    let path = state.store_path.clone();
    let result = tokio::task::spawn_blocking(move || {
        let store = Store::open_read_only(&path)?;
        read(&store)
    })
    .await;
    match result {
        Ok(Ok(v)) => Json(v).into_response(),
        Ok(Err(e)) => error(StatusCode::SERVICE_UNAVAILABLE, "store", e.to_string()),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()),
    }
}

fn subject_json(s: &crate::store::SubjectRecord) -> Value {
    s.to_json()
}

/// `GET /api/v1/subjects`
async fn subjects(State(state): State<WebState>) -> Response {
    with_store(&state, |store| {
        let list: Vec<Value> = store.subjects()?.iter().map(subject_json).collect();
        Ok(json!({ "subjects": list }))
    })
    .await
}

/// `GET /api/v1/subjects/{id}/identifications`: oldest first; `in_use` marks the latest (the
/// one the daemon tracks this subject with).
async fn identifications(State(state): State<WebState>, Path(id): Path<String>) -> Response {
    with_store(&state, move |store| {
        let list = store.identifications(&id)?;
        Ok(crate::store::identifications_json(&id, &list))
    })
    .await
}

/// `GET /api/v1/subjects/{id}/profile`: the latest profile (null when none).
async fn profile(State(state): State<WebState>, Path(id): Path<String>) -> Response {
    with_store(&state, move |store| {
        let latest = store.latest_profile(&id)?;
        Ok(match latest {
            Some((pid, p)) => json!({ "subject": id, "id": pid, "profile": p }),
            None => json!({ "subject": id, "id": null, "profile": null }),
        })
    })
    .await
}

/// `GET /api/v1/subjects/{id}/assessments`: the subject's guided assessments, oldest first, as
/// `sesc assessments SUBJECT --json` lists them (docs/assessments.md).
async fn assessments(State(state): State<WebState>, Path(id): Path<String>) -> Response {
    with_store(&state, move |store| {
        let list = store.assessments(&id, None)?;
        let list = serde_json::to_value(&list).unwrap_or(Value::Null);
        Ok(json!({ "subject": id, "assessments": list }))
    })
    .await
}

/// `GET /api/v1/assessments/kinds`: each kind's trials and the daemon's default lengths, so
/// the page shows the defaults `assess_start` applies without copying them.
async fn assessment_kinds() -> Response {
    use crate::assessment::kinds::{self, Kind, Options};
    let list: Vec<Value> = Kind::ALL
        .into_iter()
        .map(|kind| {
            let trials = kinds::plan(kind, &Options::default()).unwrap_or_default();
            json!({
                "kind": kind.name(),
                "default_trial_s": kind.default_trial_s(),
                "default_settle_s": kind.default_settle_s(),
                "trials": trials.iter().map(|t| t.condition.key()).collect::<Vec<_>>(),
                "needs_confirm": trials.iter().any(|t| t.needs_confirm),
            })
        })
        .collect();
    Json(json!({
        "kinds": list,
        "trial_s": {"min": kinds::MIN_TRIAL_S, "max": kinds::MAX_TRIAL_S},
        "settle_s": {"min": 1.0, "max": 60.0},
    }))
    .into_response()
}

#[derive(serde::Deserialize)]
struct SessionsQuery {
    subject: Option<String>,
}

/// `GET /api/v1/sessions[?subject=ID]`
async fn sessions(State(state): State<WebState>, Query(q): Query<SessionsQuery>) -> Response {
    with_store(&state, move |store| {
        let list: Vec<Value> = store
            .sessions(q.subject.as_deref())?
            .iter()
            .map(|s| {
                json!({
                    "id": s.id,
                    "subject": s.subject_id,
                    "started_at": s.started_at,
                    "ended_at": s.ended_at,
                    "recording": s.recording,
                    "summary": s.summary,
                    "recording_pruned_at": s.recording_pruned_at,
                    "in_progress": s.in_progress(),
                    "interrupted": s.interrupted(),
                })
            })
            .collect();
        Ok(json!({ "sessions": list }))
    })
    .await
}

/// An `id` path segment: a positive integer, or a 400 naming `what` and the route that lists them.
pub(super) fn positive_id(text: &str, what: &str, listed_by: &str) -> Result<i64, Response> {
    text.parse::<i64>()
        .ok()
        .filter(|id| *id > 0)
        .ok_or_else(|| {
            error(
                StatusCode::BAD_REQUEST,
                "bad_argument",
                format!("{what} id {text:?}: a positive integer ({listed_by} lists them)"),
            )
        })
}

/// The session `id` as a path segment: a positive integer, or the error naming it.
pub(super) fn session_id(text: &str) -> Result<i64, Response> {
    positive_id(text, "session", "GET /api/v1/sessions")
}

/// Why a session has no series or report: unknown, no recording, pruned (404), or the
/// recording's error.
pub(super) enum SeriesError {
    NotFound(String),
    Failed(String),
}

/// `GET /api/v1/sessions/{id}/series`: the session's CoP and CoM from its recording, through
/// the offline signal path with the daemon's signal settings, decimated to at most
/// [`SERIES_MAX_POINTS`]. The CoM is the subject's latest stored SESC's; with none the series
/// has no CoM (a literature CoM is not drawn as if it were the subject's).
async fn session_series(State(state): State<WebState>, Path(id): Path<String>) -> Response {
    let id = match session_id(&id) {
        Ok(id) => id,
        Err(r) => return r,
    };
    let path = state.store_path.clone();
    let signal = state.signal;
    let result = tokio::task::spawn_blocking(move || series(&path, &signal, id)).await;
    match result {
        Ok(Ok(v)) => Json(v).into_response(),
        Ok(Err(SeriesError::NotFound(m))) => error(StatusCode::NOT_FOUND, "not_found", m),
        Ok(Err(SeriesError::Failed(m))) => error(StatusCode::SERVICE_UNAVAILABLE, "store", m),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()),
    }
}

/// The recording of session `id` and its subject: unknown, not recorded or pruned is
/// `NotFound` with the reason.
pub(super) fn session_recording(
    store: &Store,
    id: i64,
) -> Result<(PathBuf, Option<String>), SeriesError> {
    let session = store
        .sessions(None)
        .map_err(|e| SeriesError::Failed(e.to_string()))?
        .into_iter()
        .find(|s| s.id == id)
        .ok_or_else(|| SeriesError::NotFound(format!("no session {id}")))?;
    match (&session.recording, &session.recording_pruned_at) {
        (None, _) => Err(SeriesError::NotFound(format!(
            "session {id} was not recorded"
        ))),
        (Some(r), Some(when)) => Err(SeriesError::NotFound(format!(
            "session {id}: its recording {r} was deleted by the retention policy at {when}"
        ))),
        (Some(r), None) => Ok((PathBuf::from(r), session.subject_id.clone())),
    }
}

fn series(
    store_path: &std::path::Path,
    signal: &SignalSettings,
    id: i64,
) -> Result<Value, SeriesError> {
    let failed = |e: &dyn std::fmt::Display| SeriesError::Failed(e.to_string());
    let store = Store::open_read_only(store_path).map_err(|e| failed(&e))?;
    let (recording, subject) = session_recording(&store, id)?;
    let stored = match &subject {
        Some(s) => store.latest_profile(s).map_err(|e| failed(&e))?,
        None => None,
    };
    // the whole recording through the signal path is read again only when it changed
    let key = SeriesKey::of(id, &recording, stored.as_ref().map(|(i, _)| *i), *signal);
    if let Some(cached) = key.as_ref().and_then(|k| lock_series_cache().get(k)) {
        return Ok(cached);
    }
    let profile = stored.map(|(_, p)| p);
    let estimator = profile
        .as_ref()
        .map(crate::profile::Estimator::from_profile);
    let mut t_s = Vec::new();
    let mut cop_mm = Vec::new();
    let mut com_mm = Vec::new();
    crate::analysis::stream_recording(&recording, signal, None, |tick| {
        t_s.push(tick.t);
        cop_mm.push(tick.cop_mm);
        let com = match (&estimator, &tick.pose) {
            (Some(e), Some(pose)) => {
                let c = e.centre_of_mass(pose);
                Some([c.x * 1000.0, c.y * 1000.0])
            }
            _ => None,
        };
        com_mm.push(com);
    })
    .map_err(|e| failed(&e))?;
    let n = t_s.len();
    let stride = n.div_ceil(SERIES_MAX_POINTS).max(1);
    let pick = |v: &[Option<[f64; 2]>]| -> Vec<Option<[f64; 2]>> {
        v.iter().step_by(stride).copied().collect()
    };
    let series = json!({
        "session": id,
        "subject": subject,
        "recording": recording.display().to_string(),
        "ticks": n,
        "every_nth_tick": stride,
        "t_s": t_s.iter().step_by(stride).copied().collect::<Vec<f64>>(),
        "cop_board_mm": pick(&cop_mm),
        "com_board_mm": if estimator.is_some() { json!(pick(&com_mm)) } else { Value::Null },
        "com_model": if estimator.is_some() { json!("sesc") } else { Value::Null },
        "com_why_none": if estimator.is_some() {
            Value::Null
        } else {
            json!("no stored identification of this subject: no CoM of their own to draw")
        },
    });
    if let Some(k) = key {
        lock_series_cache().put(k, series.clone());
    }
    Ok(series)
}

/// The cache, also after a panic while it was held (it holds only finished series).
fn lock_series_cache() -> std::sync::MutexGuard<'static, SeriesCache> {
    SERIES_CACHE
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// `GET /api/v1/sessions/{id}/report`: the HTML report of `sesc report SESSION_ID`.
async fn session_report(State(state): State<WebState>, Path(id): Path<String>) -> Response {
    match session_id(&id) {
        Ok(id) => report(state, ReportOf::Session(id)).await,
        Err(r) => r,
    }
}

/// `GET /api/v1/assessments/{id}/report`: the HTML report of `sesc report --assessment ID`.
async fn assessment_report(State(state): State<WebState>, Path(id): Path<String>) -> Response {
    match id.parse::<i64>().ok().filter(|id| *id > 0) {
        Some(id) => report(state, ReportOf::Assessment(id)).await,
        None => error(
            StatusCode::BAD_REQUEST,
            "bad_argument",
            format!(
                "assessment id {id:?}: a positive integer (GET /api/v1/subjects/{{id}}/assessments \
                 lists them)"
            ),
        ),
    }
}

/// The report `of`, framed by the page (its own CSP), or the report's error (404).
async fn report(state: WebState, of: ReportOf) -> Response {
    let Some(report) = state.report.clone() else {
        return error(
            StatusCode::NOT_IMPLEMENTED,
            "unavailable",
            "this daemon was started without the report (run it as `sesc daemon`)",
        );
    };
    match tokio::task::spawn_blocking(move || report(of)).await {
        Ok(Ok(html)) => (
            [
                (header::CONTENT_TYPE, "text/html; charset=utf-8"),
                (
                    header::CONTENT_SECURITY_POLICY,
                    REPORT_CONTENT_SECURITY_POLICY,
                ),
            ],
            html,
        )
            .into_response(),
        Ok(Err(m)) => error(StatusCode::NOT_FOUND, "report", m),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string()),
    }
}

/// `GET /api/v1/stream`: the socket protocol over a WebSocket, one JSON message per text
/// message both ways.
async fn stream(
    State(state): State<WebState>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    axum::Extension(role): axum::Extension<Role>,
    ws: WebSocketUpgrade,
) -> Response {
    let open = state.streams_open.fetch_add(1, Ordering::SeqCst);
    if open >= state.options.max_clients {
        state.streams_open.fetch_sub(1, Ordering::SeqCst);
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "busy",
            format!("too many clients ({open} connected)"),
        );
    }
    let slot = OpenStream(Arc::clone(&state.streams_open));
    ws.max_message_size(MAX_WS_MESSAGE_BYTES)
        .on_upgrade(move |socket| async move {
            relay(socket, state, role, format!("web {peer}")).await;
            drop(slot);
        })
}

/// One place among the open WebSockets, given back on drop.
struct OpenStream(Arc<AtomicUsize>);

impl Drop for OpenStream {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// Relays between the WebSocket and the socket server's connection code, run on one end of a
/// socket pair: lines one way, text messages the other. A slow page stops the relay reading,
/// the pair's buffer fills, and the hub drops the oldest messages for it (`dropped`), as for a
/// slow socket client.
async fn relay(socket: WebSocket, state: WebState, role: Role, who: String) {
    let (ours, theirs) = match tokio::net::UnixStream::pair() {
        Ok(pair) => pair,
        Err(e) => {
            tracing::error!("web: cannot make a socket pair for {who}: {e}");
            return;
        }
    };
    let server = tokio::spawn(serve_connection(
        theirs,
        role,
        who.clone(),
        Arc::clone(&state.hub),
        state.commands.clone(),
        state.shutdown.clone(),
        Arc::clone(&state.options),
    ));
    let (rd, mut wr) = ours.into_split();
    let (mut ws_tx, mut ws_rx) = socket.split();
    let down = tokio::spawn(async move {
        let mut lines = BufReader::new(rd).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            if ws_tx.send(Message::Text(line.into())).await.is_err() {
                return;
            }
        }
        // The connection ended (a bye was its last line).
        let _ = ws_tx.send(Message::Close(None)).await;
    });
    while let Some(Ok(message)) = ws_rx.next().await {
        let text = match message {
            Message::Text(t) => t.as_str().to_string(),
            Message::Binary(b) => String::from_utf8_lossy(&b).into_owned(),
            Message::Close(_) => break,
            Message::Ping(_) | Message::Pong(_) => continue,
        };
        // One message is one request: a newline inside it (never valid inside a JSON string)
        // must not split it into two.
        let mut line = text.replace(['\n', '\r'], " ");
        line.push('\n');
        if wr.write_all(line.as_bytes()).await.is_err() {
            break;
        }
    }
    // The page left: the connection reads its end, answers what it had and closes.
    let _ = wr.shutdown().await;
    drop(wr);
    let _ = tokio::time::timeout(Duration::from_secs(3), server).await;
    down.abort();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second request for an unchanged recording is the first one's series: the recording
    /// is replaced by garbage of the same size and modification time, and the series comes
    /// back unchanged; once the recording changes, it is read again (and its error given).
    #[test]
    fn the_series_of_an_unchanged_recording_is_not_read_again() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = crate::simulate::SimulationConfig::new(7);
        config.postures = 2;
        let session = crate::simulate::simulate(&config).unwrap();
        let recording = dir.path().join("s.jsonl");
        let mut w = crate::recording::RecordingWriter::create(&recording, &session.header).unwrap();
        for r in &session.records {
            w.write(r).unwrap();
        }
        w.finish().unwrap();
        let store_path = dir.path().join("store.sqlite");
        let mut store = Store::open(&store_path).unwrap();
        let id = store
            .start_session(
                Some("sim-1"),
                "2026-01-01T00:00:00Z",
                Some(recording.to_str().unwrap()),
            )
            .unwrap();
        drop(store);
        let signal = SignalSettings::default();
        let Ok(first) = series(&store_path, &signal, id) else {
            panic!("no series")
        };
        assert!(first["ticks"].as_u64().unwrap() > 100, "{}", first["ticks"]);

        let modified = std::fs::metadata(&recording).unwrap().modified().unwrap();
        let size = std::fs::metadata(&recording).unwrap().len() as usize;
        std::fs::write(&recording, vec![b'x'; size]).unwrap();
        let f = std::fs::File::options()
            .write(true)
            .open(&recording)
            .unwrap();
        f.set_modified(modified).unwrap();
        drop(f);
        let Ok(again) = series(&store_path, &signal, id) else {
            panic!("the unchanged recording was read again")
        };
        assert_eq!(again, first);

        std::fs::write(&recording, vec![b'x'; size + 1]).unwrap();
        match series(&store_path, &signal, id) {
            Err(SeriesError::Failed(m)) => assert!(m.contains("s.jsonl"), "{m}"),
            Err(SeriesError::NotFound(m)) => panic!("{m}"),
            Ok(_) => panic!("a changed recording was not read again"),
        }
    }
}
