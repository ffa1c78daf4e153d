//! The HTTP routes besides the websocket: the page at `/`, the recorded trial logs at
//! `/sessions` and the camera's view at `/camera.mjpeg` (both with the token), the model set
//! at `/models/`.

use super::App;
use crate::config::MODEL_SET_FILES;
use crate::hub::same_token;
use axum::extract::{Query, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use catheter_wire as wire;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// The routes, with the websocket's, over `app`.
pub(super) fn router(app: Arc<App>) -> Router {
    let recordings = Router::new()
        .route("/sessions", get(sessions))
        .route("/sessions/{name}", get(session_file))
        .route("/camera.mjpeg", get(camera_view))
        .route_layer(axum::middleware::from_fn_with_state(app.clone(), require_token));
    let www = app.cfg.www.clone();
    Router::new().route("/ws", get(super::ws::upgrade)).merge(recordings).route("/models/{name}", get(model_file)).with_state(app).merge(page(www))
}

/// The query of a route that needs the bridge's token.
#[derive(serde::Deserialize)]
struct TokenQuery {
    token: Option<String>,
}

/// The layer in front of the routes that need `?token=`: the bridge's token, or 401.
async fn require_token(State(app): State<Arc<App>>, Query(q): Query<TokenQuery>, request: Request, next: Next) -> Response {
    if q.token.is_some_and(|t| same_token(&t, &app.cfg.token)) {
        next.run(request).await
    } else {
        (StatusCode::UNAUTHORIZED, "the token is missing or wrong\n").into_response()
    }
}

/// `GET /sessions?token=T`: the recorded trial logs, newest first, as
/// `{"files":[{"name":...,"bytes":...}]}` (the page's diagnosis reads them).
async fn sessions(State(app): State<Arc<App>>) -> Response {
    let Some(dir) = &app.cfg.record else { return (StatusCode::NOT_FOUND, "this bridge records nothing (start it with --record DIR)\n").into_response() };
    let mut files: Vec<(String, u64)> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| Some((e.file_name().into_string().ok()?, e.metadata().ok()?.len())))
                .filter(|(n, _)| n.ends_with(".csv"))
                .collect()
        })
        .unwrap_or_default();
    files.sort_by(|a, b| b.0.cmp(&a.0));
    let list = wire::SessionList { files: files.into_iter().map(|(name, bytes)| wire::SessionFile { name, bytes }).collect() };
    ([(header::CONTENT_TYPE, "application/json")], serde_json::to_string(&list).expect("a list always serialises")).into_response()
}

/// `GET /sessions/NAME?token=T`: one recorded trial log.
async fn session_file(axum::extract::Path(name): axum::extract::Path<String>, State(app): State<Arc<App>>) -> Response {
    let ok_name = name.ends_with(".csv") && !name.contains(['/', '\\']) && !name.starts_with('.');
    match (&app.cfg.record, ok_name) {
        (Some(dir), true) => match std::fs::read_to_string(dir.join(&name)) {
            Ok(t) => ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], t).into_response(),
            Err(_) => (StatusCode::NOT_FOUND, "no such recording\n").into_response(),
        },
        _ => (StatusCode::NOT_FOUND, "no such recording\n").into_response(),
    }
}

/// `GET /camera.mjpeg?token=T`: the camera's view (the frame with the workspace's axes and
/// the detection) as an MJPEG stream (`multipart/x-mixed-replace`, which an `<img>` shows),
/// each new view as it is made, at most every [`crate::camera::VIEW_PERIOD_S`].
async fn camera_view(State(app): State<Arc<App>>) -> Response {
    let Some(slot) = app.view.clone() else {
        return (StatusCode::NOT_FOUND, "this bridge's tracker has no camera (--tracker camera:DEVICE or virtual-camera)\n").into_response();
    };
    const BOUNDARY: &str = "catheterframe";
    let period = Duration::from_secs_f64(crate::camera::VIEW_PERIOD_S / 2.0);
    let frames = futures_util::stream::unfold((slot, 0u64), move |(slot, last)| async move {
        loop {
            let next = {
                let v = slot.lock().unwrap();
                (v.seq != last && !v.jpeg.is_empty()).then(|| (v.seq, v.jpeg.clone()))
            };
            match next {
                Some((seq, jpeg)) => {
                    let mut part = format!("--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n", jpeg.len()).into_bytes();
                    part.extend_from_slice(&jpeg);
                    part.extend_from_slice(b"\r\n");
                    return Some((Ok::<_, std::convert::Infallible>(axum::body::Bytes::from(part)), (slot, seq)));
                }
                None => tokio::time::sleep(period).await,
            }
        }
    });
    (
        [(header::CONTENT_TYPE, format!("multipart/x-mixed-replace; boundary={BOUNDARY}")), (header::CACHE_CONTROL, "no-store".to_string())],
        axum::body::Body::from_stream(frames),
    )
        .into_response()
}

/// `GET /models/NAME`: a file of the model set given with `--models` (the page loads it).
async fn model_file(axum::extract::Path(name): axum::extract::Path<String>, State(app): State<Arc<App>>) -> Response {
    match (&app.cfg.models, MODEL_SET_FILES.contains(&name.as_str())) {
        (Some(dir), true) => match std::fs::read(dir.join(&name)) {
            Ok(b) => {
                let kind = if name.ends_with(".json") { "application/json" } else { "application/octet-stream" };
                ([(header::CONTENT_TYPE, kind)], b).into_response()
            }
            Err(_) => (StatusCode::NOT_FOUND, "no such model file\n").into_response(),
        },
        _ => (StatusCode::NOT_FOUND, "this bridge serves no model set (start it with --models DIR)\n").into_response(),
    }
}

/// The static files of `www`.
fn page(www: Option<PathBuf>) -> Router {
    match www {
        Some(dir) => Router::new().fallback_service(tower_http::services::ServeDir::new(dir)),
        None => Router::new().fallback(|| async { (StatusCode::NOT_FOUND, "this bridge serves no page (start it with --www DIR)\n") }),
    }
}

/// Serve only the files of `root` on `listener` (no rig).
pub async fn serve(listener: tokio::net::TcpListener, root: PathBuf) -> std::io::Result<()> {
    axum::serve(listener, page(Some(root))).await
}
