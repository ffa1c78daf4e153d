//! `/ws`: the origin check at the handshake, then one task per client that hands the hub what
//! the client sends ([`super::Event`]) and sends the client what the hub says.

use super::{App, Event};
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use catheter_wire::MAX_FRAME_BYTES;
use std::sync::Arc;
use tokio::sync::{mpsc, oneshot};

/// The handshake: a foreign origin is refused.
pub(super) async fn upgrade(ws: WebSocketUpgrade, headers: HeaderMap, State(app): State<Arc<App>>) -> Response {
    if let Some(o) = headers.get(header::ORIGIN) {
        let origin = o.to_str().unwrap_or("");
        if !app.origin_allowed(origin) {
            return (StatusCode::FORBIDDEN, format!("origin '{origin}' is not allowed; start the bridge with --allow-origin {origin} to allow it\n"))
                .into_response();
        }
    }
    ws.max_message_size(MAX_FRAME_BYTES).max_frame_size(MAX_FRAME_BYTES).on_upgrade(move |s| client(s, app))
}

/// One client's connection: until either side closes it.
async fn client(mut socket: WebSocket, app: Arc<App>) {
    let (tx, mut rx) = mpsc::channel::<Utf8Bytes>(super::CLIENT_QUEUE_LEN);
    let (id_tx, id_rx) = oneshot::channel();
    if app.events.send(Event::Connect { tx, id: id_tx }).is_err() {
        return;
    }
    let Ok(id) = id_rx.await else { return };
    loop {
        tokio::select! {
            m = socket.recv() => {
                let now = app.now_s();
                let event = match m {
                    Some(Ok(Message::Text(t))) => Event::Text(now, id, t.as_str().to_string()),
                    Some(Ok(Message::Binary(_))) => Event::Binary(now, id),
                    Some(Ok(_)) => continue,
                    Some(Err(_)) | None => break,
                };
                if app.events.send(event).is_err() {
                    break;
                }
            }
            out = rx.recv() => match out {
                Some(text) => if socket.send(Message::Text(text)).await.is_err() { break },
                // The hub closed this client.
                None => break,
            },
        }
    }
    let _ = app.events.send(Event::Disconnect(app.now_s(), id));
}
