//! Accepting connections: HTTP/1.1 through hyper's connection builder (rather than
//! `axum::serve`, which does not expose them) so that the server sets
//!
//! - a time-out for reading a request's headers (a client that trickles its headers, or
//!   opens a connection and sends nothing, is disconnected);
//! - hyper's header buffer and header count, as a backstop above the tighter limits of
//!   [`super::limits`] that answer problem+json;
//!
//! and keeps graceful shutdown: once `signal` completes, no connection is accepted, idle ones
//! close, and in-flight requests finish before [`serve_connections`] returns.

use std::future::Future;
use std::time::Duration;

use axum::Router;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;
use tokio::net::TcpListener;

use super::ServeArgs;

/// hyper's own default buffer (≈ 400 KiB); grown if our limits need more.
const HYPER_DEFAULT_BUF: usize = 8192 + 4096 * 100;

pub async fn serve_connections(
    listener: TcpListener,
    app: Router,
    args: &ServeArgs,
    signal: impl Future<Output = ()>,
) {
    let mut builder = http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(Duration::from_secs_f64(args.header_read_timeout_s))
        .max_buf_size(HYPER_DEFAULT_BUF.max(2 * (args.max_header_bytes + args.max_uri_bytes)))
        .max_headers(2 * args.max_headers.max(50));
    let graceful = GracefulShutdown::new();
    let mut signal = std::pin::pin!(signal);
    loop {
        let stream = tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(e) => {
                    // Out of file descriptors and the like: wait instead of spinning.
                    tracing::warn!(error = %e, "cannot accept a connection");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                    continue;
                }
            },
            _ = &mut signal => break,
        };
        let service = TowerToHyperService::new(app.clone());
        let conn = builder.serve_connection(TokioIo::new(stream), service);
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(error = %e, "connection ended with an error");
            }
        });
    }
    drop(listener);
    graceful.shutdown().await;
}
