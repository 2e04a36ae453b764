//! The HTTP/1.1 connections of the server (hyper, under axum's router): a header read timeout, a
//! bound on the request head, graceful shutdown, and the API's JSON error body on the answers
//! hyper writes by itself when a request cannot even be parsed (400 for a malformed request line
//! or header, 431 for a head over [`MAX_HEAD_BYTES`], 414 for a URL hyper cannot hold).
//!
//! Every connection takes a place in [`Connections`] (capped in all and per peer address); one
//! that finds no place is answered 503 `too_many_connections` and closed at once.
//!
//! *Invariant*: every answer the server gives has the API's error shape when it is an error,
//! and a client that stalls in the middle of its request is dropped after the header (or body)
//! timeout instead of holding a connection open.

use crate::connections::{Connections, InFlight};
use axum::body::{Body, HttpBody};
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::TcpListener;

/// The largest request head (request line and headers) the server reads: a larger one gets 431.
pub const MAX_HEAD_BYTES: usize = 64 * 1024;

/// How long a shutdown waits for the connections in flight to finish.
pub const SHUTDOWN_GRACE: Duration = Duration::from_millis(1000);

/// Serve `app` on `listener` until `shutdown` resolves, then wait for the requests in flight.
pub async fn serve(
    listener: TcpListener,
    app: axum::Router,
    header_timeout: Duration,
    connections: Arc<Connections>,
    shutdown: impl Future<Output = ()>,
) -> io::Result<()> {
    let mut builder = http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(header_timeout)
        .max_buf_size(MAX_HEAD_BYTES);
    let graceful = GracefulShutdown::new();
    tokio::pin!(shutdown);
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            () = &mut shutdown => break,
        };
        let (tcp, peer) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of file descriptors and the like: the listener itself is fine.
                tracing::warn!("accepting a connection: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Some((slot, gave_way)) = connections.admit(peer.ip()) else {
            refuse(tcp, &connections);
            continue;
        };
        let _ = tcp.set_nodelay(true);
        let conn_state = slot.conn.clone();
        let start = connections.start();
        let router = app.clone();
        let service = TowerToHyperService::new(tower::service_fn(
            move |req: axum::http::Request<hyper::body::Incoming>| {
                let in_flight = conn_state.begin(start);
                let router = router.clone();
                async move {
                    let res = tower::ServiceExt::oneshot(router, req).await?;
                    Ok::<_, std::convert::Infallible>(res.map(|body| {
                        Body::new(Tracked {
                            body,
                            _in_flight: in_flight,
                        })
                    }))
                }
            },
        ));
        let conn = builder.serve_connection(TokioIo::new(JsonErrors::new(tcp)), service);
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            tokio::select! {
                done = conn => {
                    if let Err(e) = done {
                        tracing::debug!("connection: {e}");
                    }
                }
                // It gave way to a new connection (it was the idlest at the cap).
                () = slot.conn.evicted.notified() => {}
            }
            drop(slot);
        });
        // The connection that gave way closes before the next is accepted: closing sockets
        // never pile up past the cap (a bound on the wait, should its task be slow to run).
        if let Some(old) = gave_way {
            let _ = tokio::time::timeout(Duration::from_millis(200), old.closed.notified()).await;
        }
    }
    drop(listener);
    // Requests in flight answer at once (sessions stop after their tick in flight); a
    // connection that still holds on after the grace period (a client in the middle of sending
    // its head, say) is dropped rather than keeping the server from exiting.
    if tokio::time::timeout(SHUTDOWN_GRACE, graceful.shutdown())
        .await
        .is_err()
    {
        tracing::info!(
            "shutting down: connections still open after {SHUTDOWN_GRACE:?} are dropped"
        );
    }
    Ok(())
}

/// Answer a connection that found no place 503 and close it, without waiting for it: what the
/// socket takes at once is sent, the rest is dropped.
fn refuse(tcp: tokio::net::TcpStream, connections: &Connections) {
    let l = connections.limits();
    let body = serde_json::json!({"error": {
        "code": "too_many_connections",
        "message": format!(
            "the server has {} connections open (at most {} in all, {} per address: swarmstep serve --max-connections, --max-connections-per-ip), each with a request in flight; try again",
            connections.open(), l.max, l.per_ip
        ),
    }})
    .to_string();
    let answer = format!(
        "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/json\r\ncontent-length: {}\r\nretry-after: 1\r\nconnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = tcp.try_write(answer.as_bytes());
    tracing::debug!("refused a connection: at the cap, and none idle");
}

/// A response body that keeps its request counted as in flight on its connection until it is
/// sent (or dropped): a live stream is in flight for as long as it streams.
struct Tracked {
    body: Body,
    _in_flight: InFlight,
}

impl HttpBody for Tracked {
    type Data = axum::body::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<hyper::body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.get_mut().body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> hyper::body::SizeHint {
        self.body.size_hint()
    }
}

/// A connection's stream that gives hyper's own error answers (a status line and
/// `content-length: 0`, nothing else) the API's JSON error body. The router's answers always
/// carry a body or a content type, so they pass through untouched.
struct JsonErrors<T> {
    inner: T,
    /// The answer being written instead of hyper's, and how much of it is out.
    pending: Option<(Vec<u8>, usize)>,
}

impl<T> JsonErrors<T> {
    fn new(inner: T) -> JsonErrors<T> {
        JsonErrors {
            inner,
            pending: None,
        }
    }
}

/// The answer to write instead of `buf`, if `buf` is one of hyper's bodiless error answers.
fn replacement(buf: &[u8]) -> Option<Vec<u8>> {
    let head = buf.strip_prefix(b"HTTP/1.1 ")?;
    if !head.ends_with(b"\r\n\r\n") {
        return None;
    }
    let text = std::str::from_utf8(head).ok()?;
    let (status, code, message) = match text.get(..3)? {
        "400" => (
            "400 Bad Request",
            "bad_request",
            "the request is not valid HTTP/1.1: it must start with a line `METHOD /path HTTP/1.1`, then `Name: value` header lines, then an empty line",
        ),
        "414" => (
            "414 URI Too Long",
            "uri_too_long",
            "the request's URL is too long for the server; send the data in a JSON body",
        ),
        "431" => (
            "431 Request Header Fields Too Large",
            "headers_too_large",
            "the request's line and headers are larger than the server reads (64 KiB, or more than 100 headers); send fewer or shorter headers",
        ),
        _ => return None,
    };
    let bodiless = text
        .split("\r\n")
        .any(|line| line.eq_ignore_ascii_case("content-length: 0"));
    let typed = text.to_ascii_lowercase().contains("\r\ncontent-type:");
    if !bodiless || typed {
        return None;
    }
    let body = serde_json::json!({"error": {"code": code, "message": message}}).to_string();
    Some(
        format!(
            "HTTP/1.1 {status}\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
            body.len()
        )
        .into_bytes(),
    )
}

impl<T: AsyncRead + Unpin> AsyncRead for JsonErrors<T> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_read(cx, buf)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for JsonErrors<T> {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if this.pending.is_none() {
            match replacement(buf) {
                Some(answer) => this.pending = Some((answer, 0)),
                None => return Pin::new(&mut this.inner).poll_write(cx, buf),
            }
        }
        // Hyper retries a write that is pending with the same bytes: finish the replacement,
        // then report all of hyper's bytes written.
        while let Some((answer, done)) = &mut this.pending {
            if *done == answer.len() {
                this.pending = None;
                break;
            }
            match Pin::new(&mut this.inner).poll_write(cx, &answer[*done..]) {
                Poll::Ready(Ok(0)) => return Poll::Ready(Err(io::ErrorKind::WriteZero.into())),
                Poll::Ready(Ok(n)) => *done += n,
                Poll::Ready(Err(e)) => return Poll::Ready(Err(e)),
                Poll::Pending => return Poll::Pending,
            }
        }
        Poll::Ready(Ok(buf.len()))
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_hypers_bodiless_error_answers_are_replaced() {
        let hyper400 = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 0\r\ndate: Thu, 01 Jan 2026 00:00:00 GMT\r\n\r\n";
        let out = String::from_utf8(replacement(hyper400).expect("replaced")).expect("utf-8");
        assert!(out.starts_with("HTTP/1.1 400 Bad Request\r\n"), "{out}");
        let body = out.split("\r\n\r\n").nth(1).expect("body");
        let v: serde_json::Value = serde_json::from_str(body).expect("json");
        assert_eq!(v["error"]["code"], "bad_request");
        assert!(out.contains(&format!("content-length: {}\r\n", body.len())));
        let hyper431 = b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-length: 0\r\n\r\n";
        assert!(replacement(hyper431).is_some());

        // The router's own answers, with a body or a type, pass through.
        let ours = b"HTTP/1.1 400 Bad Request\r\ncontent-type: application/json\r\ncontent-length: 0\r\n\r\n";
        assert!(replacement(ours).is_none());
        let with_body = b"HTTP/1.1 400 Bad Request\r\ncontent-length: 2\r\n\r\n{}";
        assert!(replacement(with_body).is_none());
        assert!(replacement(b"HTTP/1.1 204 No Content\r\ncontent-length: 0\r\n\r\n").is_none());
        assert!(replacement(b"{\"error\": 1}").is_none());
    }
}
