//! The server's embedded Zenoh peer (listening, and connected to routers, retried) and the
//! sessions' attach keys.

/// Default listen endpoint of `swarmstep serve --zenoh`.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Retry of the connections to routers (`--zenoh-connect`): first retry after this many ms,
/// then twice as long each time up to [`CONNECT_RETRY_MAX_MS`]. A router that restarts is
/// reconnected to within about a second of coming back.
pub const CONNECT_RETRY_INIT_MS: u64 = 200;
pub const CONNECT_RETRY_MAX_MS: u64 = 1000;

/// Why the Zenoh side could not do something.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    #[error("zenoh config: {0}")]
    Config(String),
    #[error("cannot open the zenoh session on {endpoint}: {message}")]
    Open { endpoint: String, message: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

pub(crate) fn zerr(e: impl std::fmt::Display) -> RemoteError {
    RemoteError::Zenoh(e.to_string())
}

/// A new attach key: 128 bits from the operating system's random source, as 32 hex digits.
pub fn new_attach_key() -> Result<String, RemoteError> {
    use rand_core::TryRngCore;
    let mut bytes = [0u8; 16];
    rand_core::OsRng
        .try_fill_bytes(&mut bytes)
        .map_err(|e| RemoteError::Zenoh(format!("no random source for an attach key: {e}")))?;
    Ok(hex::encode(bytes))
}

/// The server's peer config: listening on `listen`, connected to the routers at `connect`
/// (retried in the background until they answer, and again whenever a link drops), multicast
/// scouting off.
pub fn peer_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, RemoteError> {
    let mut config = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        config
            .insert_json5(k, &v)
            .map_err(|e| RemoteError::Config(format!("{k}: {e}")))
    };
    set("mode", "\"peer\"".into())?;
    // Set even when empty: a peer's default is to listen on every interface.
    set("listen/endpoints", serde_json::json!(listen).to_string())?;
    set("scouting/multicast/enabled", "false".into())?;
    if !connect.is_empty() {
        set("connect/endpoints", serde_json::json!(connect).to_string())?;
        // Never give up on a router: open does not wait for it, and a dropped link is retried.
        set("connect/timeout_ms", "-1".into())?;
        set("connect/exit_on_failure", "false".into())?;
        set(
            "connect/retry",
            serde_json::json!({
                "period_init_ms": CONNECT_RETRY_INIT_MS,
                "period_max_ms": CONNECT_RETRY_MAX_MS,
                "period_increase_factor": 2.0,
            })
            .to_string(),
        )?;
    }
    Ok(config)
}

/// Open the server's peer session ([`peer_config`]).
pub async fn open(listen: &[String], connect: &[String]) -> Result<zenoh::Session, RemoteError> {
    zenoh::open(peer_config(listen, connect)?)
        .await
        .map_err(|e| RemoteError::Open {
            endpoint: listen
                .iter()
                .map(|l| format!("listen {l}"))
                .chain(connect.iter().map(|c| format!("connect {c}")))
                .collect::<Vec<_>>()
                .join(", "),
            message: e.to_string(),
        })
}
