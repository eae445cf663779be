//! The monitor's HTTP server (thread `sflm-http`, axum on a current-thread tokio runtime; the
//! [module doc](super) says why): the page and its assets, `GET /api/status` (the status JSON),
//! `GET /api/events` (the same as Server-Sent Events, at most [`SSE_PERIOD`] apart),
//! `GET /api/frame.jpg` (the latest picture), `GET /api/session` (whether the request's token
//! lets it drive) and `POST /api/command` (one command in its text form, the body: `master
//! off`, `nozzle 3 on`, `threshold 20`, `canopy 0.8 1.6`, `canopy auto`, `mark row 12`).

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context as _;
use axum::Router;
use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use sflm_control::{Command, CommandError, CommandSender};

use super::Shared;
use super::draw::Published;

/// Largest command body, bytes (a mark is at most 200 characters).
pub const MAX_BODY: usize = 1024;
/// Shortest time between two statuses on one event stream.
pub const SSE_PERIOD: Duration = Duration::from_millis(100);
/// Longest mark, characters (the controller's limit, which it checks again).
const MAX_MARK_CHARS: usize = 200;
/// The header that carries the token.
pub const TOKEN_HEADER: &str = "x-sflm-token";

const PAGE: &str = include_str!("page.html");
const SCRIPT: &str = include_str!("page.js");
const STYLE: &str = include_str!("page.css");
/// Nothing but this monitor's own scripts, styles and pictures; never inside another page's
/// frame (no clickjacking).
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; connect-src 'self'; \
                   frame-ancestors 'none'; base-uri 'none'; form-action 'none'";

/// A new token: 128 bits from the operating system, as 32 hexadecimal digits.
pub fn new_token() -> anyhow::Result<String> {
    let mut bytes = [0u8; 16];
    getrandom::getrandom(&mut bytes).map_err(|e| anyhow::anyhow!("making the monitor's token: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// What every request handler shares.
pub struct App {
    token: String,
    commands: CommandSender,
    published: Published,
    shared: Arc<Shared>,
}

impl App {
    /// The server's state.
    pub(super) fn new(token: String, commands: CommandSender, published: Published, shared: Arc<Shared>) -> Self {
        Self {
            token,
            commands,
            published,
            shared,
        }
    }

    /// The request carries the token: in [`TOKEN_HEADER`], `Authorization: Bearer`, or the
    /// query's `token`. `None`: it carries none.
    fn token_ok(&self, headers: &HeaderMap, uri: &Uri) -> Option<bool> {
        let given = headers
            .get(TOKEN_HEADER)
            .and_then(|v| v.to_str().ok())
            .map(str::to_owned)
            .or_else(|| {
                headers
                    .get(header::AUTHORIZATION)
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.strip_prefix("Bearer "))
                    .map(str::to_owned)
            })
            .or_else(|| query_token(uri))?;
        Some(same_secret(given.trim().as_bytes(), self.token.as_bytes()))
    }
}

/// The `token` of a query string.
fn query_token(uri: &Uri) -> Option<String> {
    uri.query()?
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .map(str::to_owned)
}

/// `a == b` in a time that does not depend on where they differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// `None` when the request comes from this monitor's own page or from no page (no `Origin`,
/// no `Referer`: a program); else why it is refused.
fn foreign_origin(headers: &HeaderMap) -> Option<String> {
    let text = |name| {
        headers
            .get(name)
            .map(|v: &HeaderValue| v.to_str().unwrap_or("(not text)"))
    };
    let host = text(header::HOST);
    let (what, value) = match (text(header::ORIGIN), text(header::REFERER)) {
        (Some(o), _) => ("Origin", o),
        (None, Some(r)) => ("Referer", r),
        (None, None) => return None,
    };
    let named = value
        .strip_prefix("http://")
        .map(|rest| rest.split(['/', '?', '#']).next().unwrap_or(""));
    match (named, host) {
        (Some(n), Some(h)) if !n.is_empty() && n.eq_ignore_ascii_case(h) => None,
        _ => Some(format!(
            "refused: a request from another origin ({what} {value:?} is not this monitor, http://{})",
            host.unwrap_or("(no Host)")
        )),
    }
}

/// A plain-text answer.
fn text(status: StatusCode, body: impl Into<String>) -> Response {
    let mut body = body.into();
    body.push('\n');
    (status, [(header::CONTENT_TYPE, "text/plain; charset=utf-8")], body).into_response()
}

/// A JSON answer, never cached.
fn json(status: StatusCode, body: String) -> Response {
    (
        status,
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
        .into_response()
}

/// The checks a command passes before it is queued (the controller checks again when it
/// applies it): the nozzle exists, the threshold and the band are in their ranges.
fn check(command: &Command, nozzles: usize) -> Result<(), String> {
    match command {
        Command::Nozzle { nozzle, .. } if nozzles > 0 && !(1..=nozzles).contains(nozzle) => {
            Err(format!("no nozzle {nozzle} (expected 1 ..= {nozzles})"))
        }
        Command::Threshold { on_pct, off_pct } => {
            if !(on_pct.is_finite() && (0.0..=100.0).contains(on_pct)) {
                return Err(format!("invalid threshold {on_pct} % (expected 0 ..= 100)"));
            }
            match off_pct {
                Some(off) if !(off.is_finite() && (0.0..=*on_pct).contains(off)) => Err(format!(
                    "invalid closing threshold {off} % (expected 0 ..= the opening threshold, {on_pct} %)"
                )),
                _ => Ok(()),
            }
        }
        Command::CanopyBand { near_m, far_m } => {
            if near_m.is_finite() && far_m.is_finite() && 0.0 < *near_m && near_m < far_m && *far_m <= 1e6 {
                Ok(())
            } else {
                Err(format!(
                    "invalid canopy band {near_m}–{far_m} m (expected 0 < NEAR < FAR metres)"
                ))
            }
        }
        Command::Mark(text) => {
            let chars = text.chars().count();
            if chars > MAX_MARK_CHARS {
                return Err(format!(
                    "a mark of {chars} characters (expected at most {})",
                    MAX_MARK_CHARS
                ));
            }
            match text.chars().find(|c| c.is_control()) {
                Some(c) => Err(format!("a mark with the control character {c:?} (a mark is one line)")),
                None => Ok(()),
            }
        }
        _ => Ok(()),
    }
}

/// `POST /api/command`: origin, token, size, form, range; then queued (202).
async fn command(State(app): State<Arc<App>>, request: Request) -> Response {
    let (parts, body) = request.into_parts();
    if let Some(why) = foreign_origin(&parts.headers) {
        return text(StatusCode::FORBIDDEN, why);
    }
    match app.token_ok(&parts.headers, &parts.uri) {
        None => {
            return text(
                StatusCode::UNAUTHORIZED,
                "view only: this request carries no token (sflm run prints the address with its token at its start)",
            );
        }
        Some(false) => return text(StatusCode::FORBIDDEN, "refused: a wrong token"),
        Some(true) => {}
    }
    let too_large = || {
        text(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("refused: a command is at most {MAX_BODY} bytes"),
        )
    };
    let declared = parts
        .headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > MAX_BODY as u64) {
        return too_large();
    }
    let Ok(bytes) = axum::body::to_bytes(body, MAX_BODY).await else {
        return too_large();
    };
    let Ok(body) = std::str::from_utf8(&bytes) else {
        return text(StatusCode::BAD_REQUEST, "refused: the command is not UTF-8 text");
    };
    let command: Command = match body.parse() {
        Ok(c) => c,
        Err(e) => return text(StatusCode::BAD_REQUEST, format!("refused: {e}")),
    };
    if let Err(why) = check(&command, app.shared.nozzles.load(Ordering::Relaxed)) {
        return text(StatusCode::BAD_REQUEST, format!("refused: {why}"));
    }
    let shown = command.to_string();
    match app.commands.send(command) {
        Ok(()) => json(StatusCode::ACCEPTED, serde_json::json!({ "queued": shown }).to_string()),
        Err(e @ CommandError::QueueFull { .. }) => text(StatusCode::SERVICE_UNAVAILABLE, e.to_string()),
        Err(e) => text(StatusCode::CONFLICT, e.to_string()),
    }
}

/// `GET /api/session`: whether the request's token lets it drive.
async fn session(State(app): State<Arc<App>>, headers: HeaderMap, uri: Uri) -> Response {
    let control = app.token_ok(&headers, &uri) == Some(true);
    json(StatusCode::OK, serde_json::json!({ "control": control }).to_string())
}

/// `GET /api/status`.
async fn status(State(app): State<Arc<App>>) -> Response {
    let json_text = app.published.status.borrow().clone();
    json(StatusCode::OK, String::clone(&json_text))
}

/// `GET /api/events`: the status as Server-Sent Events (`event: status`), the current one
/// first, then each new one, at most one per [`SSE_PERIOD`]; a client that falls behind skips
/// to the latest.
async fn events(State(app): State<Arc<App>>) -> impl IntoResponse {
    let mut rx = app.published.status.subscribe();
    rx.mark_changed();
    let shared = app.shared.clone();
    let stream = futures_util::stream::unfold((rx, true), move |(mut rx, first)| {
        let shared = shared.clone();
        async move {
            if !first {
                tokio::time::sleep(SSE_PERIOD).await;
            }
            rx.changed().await.ok()?;
            let json = rx.borrow_and_update().clone();
            shared.watched();
            let event = Event::default().event("status").data(json.as_str());
            Some((Ok::<Event, Infallible>(event), (rx, false)))
        }
    });
    (
        [(header::CACHE_CONTROL, "no-store")],
        Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10))),
    )
}

/// `GET /api/frame.jpg`: the latest picture (404 before the first).
async fn frame(State(app): State<Arc<App>>) -> Response {
    app.shared.watched();
    let jpeg = app.published.picture.borrow().clone();
    if jpeg.seq == 0 {
        return text(StatusCode::NOT_FOUND, "no picture yet");
    }
    (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static("image/jpeg")),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-store")),
        ],
        Body::from(jpeg.bytes),
    )
        .into_response()
}

/// An embedded asset.
fn asset(kind: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CONTENT_SECURITY_POLICY, CSP),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

/// The routes.
pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(|| async { asset("text/html; charset=utf-8", PAGE) }))
        .route(
            "/page.js",
            get(|| async { asset("text/javascript; charset=utf-8", SCRIPT) }),
        )
        .route("/page.css", get(|| async { asset("text/css; charset=utf-8", STYLE) }))
        .route("/api/status", get(status))
        .route("/api/events", get(events))
        .route("/api/frame.jpg", get(frame))
        .route("/api/session", get(session))
        .route("/api/command", post(command))
        .fallback(|| async { text(StatusCode::NOT_FOUND, "not found") })
        .with_state(Arc::new(app))
}

/// Serves `app` on `listener` (already bound, non-blocking) from a thread of its own.
pub fn spawn(listener: std::net::TcpListener, app: App) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .context("starting the monitor's runtime")?;
    let listener = {
        let _entered = runtime.enter();
        tokio::net::TcpListener::from_std(listener).context("the monitor's socket")?
    };
    let routes = router(app);
    std::thread::Builder::new()
        .name("sflm-http".into())
        .spawn(move || {
            // A panic in a request's task ends that connection; one here ends the server; the
            // loop goes on either way, and no valve is touched.
            crate::signals::beside_the_loop();
            // Ends with the process; axum keeps accepting through passing errors (EMFILE).
            let _ = runtime.block_on(async move { axum::serve(listener, routes).await });
        })
        .context("starting the monitor's server")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn a_command_from_another_origin_is_refused_and_one_from_the_page_or_a_program_is_not() {
        let host = ("host", "127.0.0.1:8080");
        assert_eq!(foreign_origin(&headers(&[host])), None);
        assert_eq!(
            foreign_origin(&headers(&[host, ("origin", "http://127.0.0.1:8080")])),
            None
        );
        assert_eq!(
            foreign_origin(&headers(&[host, ("referer", "http://127.0.0.1:8080/?token=x")])),
            None
        );
        for (name, bad) in [
            ("origin", "http://evil.example"),
            ("origin", "http://127.0.0.1:8081"),
            ("origin", "null"),
            ("origin", "https://127.0.0.1:8080"),
            ("referer", "http://127.0.0.1:8080.evil.example/"),
            ("origin", "http://127.0.0.1:8080@evil.example"),
        ] {
            let why = foreign_origin(&headers(&[host, (name, bad)]));
            assert!(
                why.as_deref().is_some_and(|w| w.contains("another origin")),
                "{bad}: {why:?}"
            );
        }
        // An origin but no host to compare it with.
        assert!(foreign_origin(&headers(&[("origin", "http://127.0.0.1:8080")])).is_some());
    }

    #[test]
    fn the_token_is_128_random_bits_and_compared_whole() {
        let (a, b) = (new_token().unwrap(), new_token().unwrap());
        assert_eq!(a.len(), 32);
        assert!(a.bytes().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
        assert!(same_secret(a.as_bytes(), a.as_bytes()));
        assert!(!same_secret(a.as_bytes(), b.as_bytes()));
        assert!(!same_secret(a.as_bytes(), &a.as_bytes()[..31]));
        assert!(!same_secret(b"", a.as_bytes()));
    }

    #[test]
    fn out_of_range_commands_are_refused_before_the_queue() {
        let bad = |s: &str| check(&s.parse().unwrap(), 10).unwrap_err();
        assert!(bad("nozzle 11 on").contains("1 ..= 10"));
        assert!(bad("nozzle 0 off").contains("1 ..= 10"));
        assert!(bad("threshold 120").contains("0 ..= 100"));
        assert!(bad("threshold 20 30").contains("closing threshold"));
        assert!(bad("threshold NaN").contains("0 ..= 100"));
        assert!(bad("canopy 1.6 0.8").contains("NEAR < FAR"));
        assert!(bad(&format!("mark {}", "x".repeat(201))).contains("at most 200"));
        for ok in [
            "nozzle 10 on",
            "threshold 20 15",
            "canopy 0.8 1.6",
            "canopy auto",
            "master all-on",
            "mark row 12",
        ] {
            assert_eq!(check(&ok.parse().unwrap(), 10), Ok(()), "{ok}");
        }
    }
}
