//! The server's entry point, mini-redis style: [`run`] serves the API on a bound listener until
//! `shutdown` resolves, then lets every session finish its tick in flight, writes what each has
//! recorded (with a data dir), and returns. `main.rs` only parses arguments and binds.

use crate::api::{self, AppState, WebSource};
use crate::connections::{ConnectionLimits, Connections};
use crate::hosting::{Limits, Registry};
use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::net::TcpListener;

/// How a server is run.
#[derive(Debug, Clone, Default)]
pub struct ServeConfig {
    /// Where each session's journal is kept as it goes (`hosting::journal`), and its ground
    /// state and summary are written on shutdown; a server started on it again restores every
    /// session.
    pub data_dir: Option<PathBuf>,
    pub limits: Limits,
    /// Serve the web page from this directory instead of the copy built into the binary.
    pub web_dir: Option<PathBuf>,
    /// The Zenoh endpoint the embedded peer listens on for remote brains; `None` and no
    /// `zenoh_connect`: no Zenoh side (remote brains are refused).
    pub zenoh: Option<String>,
    /// Zenoh routers the embedded peer connects to (retried until they answer, and again
    /// whenever a link drops); brains then attach through them.
    pub zenoh_connect: Vec<String>,
    /// Whether a Zenoh endpoint that cannot be opened is an error (else: a warning, no Zenoh).
    pub zenoh_required: bool,
    /// Bearer token every route but `/healthz` and the web page's files asks for.
    pub token: Option<String>,
    /// How many connections are kept open (`crate::connections`).
    pub connections: ConnectionLimits,
}

/// Serve the API on `listener` until `shutdown` resolves.
///
/// On shutdown: live streams end, in-flight step requests answer with what they did, running
/// sessions stop after the tick in flight, and (with `data_dir`) each session's config, seed,
/// signal log, tick and summary are written to `data_dir/sessions/<id>/`.
pub async fn run(
    listener: TcpListener,
    config: ServeConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    if config.token.as_deref().is_some_and(|t| t.trim().is_empty()) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "the token is empty: that would serve every route without authentication; give a non-empty token, or none",
        ));
    }
    let mut registry = Registry::new(config.limits, config.data_dir);
    let mut zenoh = None;
    let mut zenoh_view = None;
    if config.zenoh.is_some() || !config.zenoh_connect.is_empty() {
        let listen: Vec<String> = config.zenoh.iter().cloned().collect();
        match crate::remote::open(&listen, &config.zenoh_connect).await {
            Ok(z) => {
                tracing::info!(
                    "remote brains attach over zenoh: listening on {listen:?}, connected to routers {:?}",
                    config.zenoh_connect
                );
                registry = registry.with_zenoh(z.clone());
                zenoh = Some(z);
                zenoh_view =
                    swarmstep_proto::api::ZenohView::new(listen, config.zenoh_connect.clone())
                        .map(Arc::new);
            }
            Err(e) if config.zenoh_required => return Err(std::io::Error::other(e.to_string())),
            Err(e) => tracing::warn!("{e}; remote brains are refused"),
        }
    }
    let registry = Arc::new(registry);
    let restored = registry.restore().await;
    if restored > 0 {
        tracing::info!("restored {restored} sessions from the data dir");
    }
    let connections = Connections::new(config.connections);
    let app = api::app(AppState {
        registry: registry.clone(),
        web: config.web_dir.map(WebSource::dir).unwrap_or_default(),
        token: config.token.map(Arc::from),
        zenoh: zenoh_view,
        connections: Some(connections.clone()),
    });
    let stopping = registry.clone();
    let signal = async move {
        shutdown.await;
        tracing::info!("shutting down: stopping sessions after their tick in flight");
        stopping.begin_shutdown();
    };
    let header_timeout = registry.limits().header_timeout;
    let served = crate::transport::serve(listener, app, header_timeout, connections, signal).await;
    registry.begin_shutdown();
    registry.wait_stopped().await;
    if let Some(z) = zenoh
        && let Err(e) = z.close().await
    {
        tracing::warn!("closing zenoh: {e}");
    }
    tracing::info!("stopped");
    served
}

/// Resolves on Ctrl-C, or on SIGTERM where there is one.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!("cannot listen for Ctrl-C: {e}");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!("cannot listen for SIGTERM: {e}");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = terminate => {},
    }
}
