//! The console's HTTP server: the embedded page, the message stream (server-sent events), the
//! review pictures and the few changes a person can make, behind [`crate::guard`].

use std::convert::Infallible;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

use ace_core::{Correction, GoalMask, PixelPoint, Verdict};
use axum::Router;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::stream::{self, Stream, StreamExt};
use serde::Deserialize;
use tokio_util::sync::CancellationToken;

use crate::guard::{Guard, guard};
use crate::hub::{Console, Message, Push};

/// Where to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The address to bind.
    pub bind: IpAddr,
    /// The port (0: any free one).
    pub port: u16,
    /// Whether an address other machines can reach is allowed.
    pub allow_remote: bool,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            bind: IpAddr::from([127, 0, 0, 1]),
            port: 0,
            allow_remote: false,
        }
    }
}

/// Why the console could not be served.
#[derive(Debug)]
#[non_exhaustive]
pub enum ServeError {
    /// A non-loopback address without `allow_remote`.
    RemoteNotAllowed(IpAddr),
    /// The address could not be bound.
    Bind(SocketAddr, std::io::Error),
}

impl std::fmt::Display for ServeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ServeError::RemoteNotAllowed(ip) => write!(
                f,
                "refusing to serve the console on {ip}: other machines could reach it, and whoever \
                 learns its URL can approve masks and move the arm, over plain HTTP that anyone on \
                 the network can read. Bind 127.0.0.1 (and use an SSH tunnel from elsewhere), or \
                 allow it explicitly (`--ui-allow-remote`, `[approval] allow_remote = true`)"
            ),
            ServeError::Bind(addr, e) => write!(f, "cannot serve the console on {addr}: {e}"),
        }
    }
}

impl std::error::Error for ServeError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ServeError::Bind(_, e) => Some(e),
            ServeError::RemoteNotAllowed(_) => None,
        }
    }
}

/// A console being served; dropping it stops the server.
#[derive(Debug)]
pub struct Served {
    /// The page's URL, with the session token.
    pub url: String,
    /// The bound address.
    pub addr: SocketAddr,
    stop: CancellationToken,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl Served {
    /// Stops the server and waits until it has.
    pub async fn shutdown(mut self) {
        self.stop.cancel();
        if let Some(t) = self.task.take() {
            let _ = t.await;
        }
    }
}

impl Drop for Served {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

#[derive(Clone)]
struct App {
    console: Console,
}

impl Console {
    /// Serves the page on `opts`' address; the returned URL carries the token.
    pub async fn serve(&self, opts: ServeOptions) -> Result<Served, ServeError> {
        if !opts.bind.is_loopback() && !opts.allow_remote {
            return Err(ServeError::RemoteNotAllowed(opts.bind));
        }
        let want = SocketAddr::new(opts.bind, opts.port);
        let listener = tokio::net::TcpListener::bind(want)
            .await
            .map_err(|e| ServeError::Bind(want, e))?;
        let addr = listener
            .local_addr()
            .map_err(|e| ServeError::Bind(want, e))?;
        let port = addr.port();
        let mut hosts = vec![
            format!("127.0.0.1:{port}"),
            format!("localhost:{port}"),
            format!("[::1]:{port}"),
        ];
        if !opts.bind.is_loopback() {
            hosts.push(match opts.bind {
                IpAddr::V4(ip) => format!("{ip}:{port}"),
                IpAddr::V6(ip) => format!("[{ip}]:{port}"),
            });
        }
        let shown = if opts.bind.is_unspecified() || opts.bind.is_loopback() {
            format!("127.0.0.1:{port}")
        } else {
            hosts.last().cloned().unwrap_or_default()
        };
        let url = format!("http://{shown}/?token={}", self.token());
        let g = Guard {
            token: self.token().to_string(),
            hosts,
        };
        let router = router(self.clone()).layer(axum::middleware::from_fn_with_state(g, guard));
        let stop = CancellationToken::new();
        let until = stop.clone();
        let task = tokio::spawn(async move {
            let serve = axum::serve(listener, router)
                .with_graceful_shutdown(async move { until.cancelled().await });
            if let Err(e) = serve.await {
                tracing::warn!("the console's server stopped: {e}");
            }
        });
        Ok(Served {
            url,
            addr,
            stop,
            task: Some(task),
        })
    }
}

fn router(console: Console) -> Router {
    Router::new()
        .route("/", get(page))
        .route("/app.js", get(script))
        .route("/style.css", get(style))
        .route("/api/stream", get(stream_messages))
        .route("/api/messages", get(all_messages))
        .route("/api/review/{id}/{picture}", get(review_picture))
        .route("/api/live.png", get(live_picture))
        .route("/api/review/{id}", post(answer))
        .route("/api/say", post(say))
        .route("/api/pause", post(pause))
        .route("/api/stop", post(stop))
        .route("/api/artifact/{*path}", get(artifact))
        .with_state(App { console })
}

async fn page(State(app): State<App>) -> Response {
    let html = crate::assets::INDEX_HTML.replace("{{TOKEN}}", app.console.token());
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], html).into_response()
}

async fn script() -> Response {
    (
        [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
        crate::assets::APP_JS,
    )
        .into_response()
}

async fn style() -> Response {
    (
        [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
        crate::assets::STYLE_CSS,
    )
        .into_response()
}

#[derive(Deserialize)]
struct Since {
    #[serde(default)]
    since: u64,
}

fn sse(m: &Message) -> SseEvent {
    SseEvent::default()
        .id(m.seq.to_string())
        .data(serde_json::to_string(m).unwrap_or_else(|_| "{}".into()))
}

/// Every message after `since` (or the `Last-Event-ID` a reconnecting tab sends), then each
/// new one as it comes. A tab that falls too far behind is dropped and reconnects from where
/// it was, so none is lost.
async fn stream_messages(
    State(app): State<App>,
    headers: HeaderMap,
    Query(q): Query<Since>,
) -> Sse<impl Stream<Item = Result<SseEvent, Infallible>>> {
    let since = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .and_then(|s| s.parse().ok())
        .unwrap_or(q.since);
    let (backlog, rx) = app.console.subscribe(since);
    let last = backlog.last().map(|m| m.seq).unwrap_or(since);
    let live = stream::unfold((rx, last), |(mut rx, last)| async move {
        loop {
            match rx.recv().await {
                Ok(m) if m.seq <= last => continue,
                Ok(m) => {
                    let seq = m.seq;
                    return Some((m, (rx, seq)));
                }
                Err(_) => return None,
            }
        }
    });
    let all = stream::iter(backlog).chain(live).map(|m| Ok(sse(&m)));
    Sse::new(all).keep_alive(KeepAlive::default())
}

async fn all_messages(State(app): State<App>) -> Response {
    let msgs: Vec<Arc<Message>> = app.console.messages();
    let msgs: Vec<&Message> = msgs.iter().map(|m| m.as_ref()).collect();
    axum::Json(msgs).into_response()
}

async fn review_picture(
    State(app): State<App>,
    Path((id, picture)): Path<(u64, String)>,
) -> Response {
    let which = picture.strip_suffix(".png").unwrap_or("");
    match app.console.picture(id, which) {
        Some(bytes) => (
            [(header::CONTENT_TYPE, "image/png")],
            bytes.as_ref().clone(),
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, "no such picture\n").into_response(),
    }
}

async fn live_picture(State(app): State<App>) -> Response {
    match app.console.live_picture() {
        Some(bytes) => (
            [(header::CONTENT_TYPE, "image/png")],
            bytes.as_ref().clone(),
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, "nothing executes yet\n").into_response(),
    }
}

/// A review's answer from the page.
#[derive(Debug, Deserialize)]
#[serde(tag = "verdict", rename_all = "kebab-case", deny_unknown_fields)]
enum Answer {
    Approve {
        #[serde(default)]
        tab: String,
    },
    Reject {
        feedback: String,
        #[serde(default)]
        tab: String,
    },
    Correct {
        pick: Option<[f32; 2]>,
        place: Option<[f32; 2]>,
        /// A negative click: not this object.
        not: Option<[f32; 2]>,
        #[serde(default)]
        tab: String,
    },
    Mask {
        mask: GoalMask,
        #[serde(default)]
        tab: String,
    },
    Abort {
        reason: String,
        #[serde(default)]
        tab: String,
    },
}

fn bad(status: StatusCode, why: impl Into<String>) -> Response {
    (
        status,
        axum::Json(serde_json::json!({ "error": why.into() })),
    )
        .into_response()
}

async fn answer(
    State(app): State<App>,
    Path(id): Path<u64>,
    body: Result<axum::Json<Answer>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let axum::Json(a) = match body {
        Ok(b) => b,
        Err(e) => return bad(StatusCode::BAD_REQUEST, format!("not an answer: {e}")),
    };
    let Some((w, h)) = app.console.review_size(id) else {
        return bad(StatusCode::NOT_FOUND, format!("there is no review {id}"));
    };
    let inside = |p: [f32; 2]| {
        (p[0] >= 0.0 && p[1] >= 0.0 && p[0] < w as f32 && p[1] < h as f32)
            .then(|| PixelPoint::new(p[0], p[1]))
            .ok_or_else(|| format!("({}, {}) is outside the {w}×{h} picture", p[0], p[1]))
    };
    let (verdict, name, detail, tab) = match a {
        Answer::Approve { tab } => (Verdict::Approve, "approve", None, tab),
        Answer::Reject { feedback, tab } => {
            let feedback = feedback.trim().to_string();
            if feedback.is_empty() {
                return bad(StatusCode::BAD_REQUEST, "say why the mask is wrong");
            }
            (
                Verdict::Reject {
                    feedback: feedback.clone(),
                },
                "reject",
                Some(feedback),
                tab,
            )
        }
        Answer::Correct {
            not: Some(p),
            pick: None,
            place: None,
            tab,
        } => {
            let p = match inside(p) {
                Ok(p) => p,
                Err(e) => return bad(StatusCode::BAD_REQUEST, e),
            };
            (
                Verdict::Correct(Correction::Exclude { points: vec![p] }),
                "correct",
                Some(format!("not the object at ({:.0}, {:.0})", p.x, p.y)),
                tab,
            )
        }
        Answer::Correct { not: Some(_), .. } => {
            return bad(
                StatusCode::BAD_REQUEST,
                "a negative click comes alone, without a pick or place point",
            );
        }
        Answer::Correct {
            pick, place, tab, ..
        } => {
            let (pick, place) = match (pick.map(inside).transpose(), place.map(inside).transpose())
            {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => return bad(StatusCode::BAD_REQUEST, e),
            };
            if pick.is_none() && place.is_none() {
                return bad(
                    StatusCode::BAD_REQUEST,
                    "a correction needs a pick or a place point",
                );
            }
            let detail = [("pick", pick), ("place", place)]
                .iter()
                .filter_map(|(n, p)| p.map(|p| format!("{n} at ({:.0}, {:.0})", p.x, p.y)))
                .collect::<Vec<_>>()
                .join(", ");
            (
                Verdict::Correct(Correction::Points { pick, place }),
                "correct",
                Some(detail),
                tab,
            )
        }
        Answer::Mask { mask, tab } => {
            if mask.size() != (w, h) {
                return bad(
                    StatusCode::BAD_REQUEST,
                    format!(
                        "the painted mask is {}×{}, the picture {w}×{h}",
                        mask.width(),
                        mask.height()
                    ),
                );
            }
            if mask.pick().area() == 0 || mask.place().area() == 0 {
                return bad(
                    StatusCode::BAD_REQUEST,
                    "a painted mask needs both a pick and a place region",
                );
            }
            (
                Verdict::Correct(Correction::Mask(mask)),
                "mask",
                Some("a painted mask".into()),
                tab,
            )
        }
        Answer::Abort { reason, tab } => (
            Verdict::Abort {
                reason: reason.clone(),
            },
            "abort",
            Some(reason),
            tab,
        ),
    };
    let tab = if tab.is_empty() {
        "a tab".to_string()
    } else {
        tab
    };
    match app.console.answer(id, verdict, name, detail, &tab) {
        Ok(()) => axum::Json(serde_json::json!({ "ok": true })).into_response(),
        Err(why) => bad(StatusCode::CONFLICT, why),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Say {
    text: String,
}

async fn say(
    State(app): State<App>,
    body: Result<axum::Json<Say>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let text = match body {
        Ok(axum::Json(s)) => s.text.trim().to_string(),
        Err(e) => return bad(StatusCode::BAD_REQUEST, format!("not a message: {e}")),
    };
    if text.is_empty() {
        return bad(StatusCode::BAD_REQUEST, "the message is empty");
    }
    if text.chars().count() > 2000 {
        return bad(
            StatusCode::BAD_REQUEST,
            "the message is longer than 2000 characters",
        );
    }
    match app.console.engine() {
        Some(h) if !app.console.is_closed() => {
            h.say(text);
            axum::Json(serde_json::json!({ "ok": true })).into_response()
        }
        _ => bad(StatusCode::CONFLICT, "no run is listening"),
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PauseBody {
    paused: bool,
}

async fn pause(
    State(app): State<App>,
    body: Result<axum::Json<PauseBody>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let paused = match body {
        Ok(axum::Json(p)) => p.paused,
        Err(e) => return bad(StatusCode::BAD_REQUEST, format!("not a pause: {e}")),
    };
    match app.console.engine() {
        Some(h) if !app.console.is_closed() => {
            h.pause(paused);
            app.console.push(Push::PauseAsked { paused });
            axum::Json(serde_json::json!({ "ok": true, "paused": paused })).into_response()
        }
        _ => bad(StatusCode::CONFLICT, "no run is listening"),
    }
}

async fn stop(State(app): State<App>) -> Response {
    match app.console.engine() {
        Some(h) if !app.console.is_closed() => {
            h.interrupt("stop pressed in the console");
            axum::Json(serde_json::json!({ "ok": true })).into_response()
        }
        _ => bad(StatusCode::CONFLICT, "no run is listening"),
    }
}

/// A picture of the run directory: PNG files under `masks/`, `overlays/` or `appearance/`
/// only, with no way out of the directory.
async fn artifact(State(app): State<App>, Path(path): Path<String>) -> Response {
    let Some(dir) = app.console.run_dir() else {
        return bad(StatusCode::NOT_FOUND, "this console has no run directory");
    };
    let parts: Vec<&str> = path.split('/').collect();
    let allowed = matches!(parts.as_slice(), [top, name]
        if ["masks", "overlays", "appearance"].contains(top)
            && name.ends_with(".png")
            && !name.starts_with('.')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)));
    if !allowed {
        return bad(StatusCode::NOT_FOUND, "not a picture of this run");
    }
    match std::fs::read(dir.join(&path)) {
        Ok(bytes) => ([(header::CONTENT_TYPE, "image/png")], bytes).into_response(),
        Err(_) => bad(StatusCode::NOT_FOUND, "no such picture"),
    }
}
