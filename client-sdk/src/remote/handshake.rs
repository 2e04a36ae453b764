//! The brain's half of attaching (docs/PROTOCOL.md, "Attaching" and "Lease keys"): a client
//! Zenoh session that rides out a dropped connection, the claim (signed with the attach key,
//! and with the lease key when the brain claims again) and the lease key it agrees, and what
//! the runner watches to notice that the server is back: whom it is connected to and whether
//! the session's token is there.

use super::{AttachConfig, RemoteError, zerr};
use std::time::Duration;
use swarmstep_proto::PROTOCOL_VERSION;
use swarmstep_proto::attach::{self, Kind};
use swarmstep_proto::lease::KeyShare;
use swarmstep_proto::remote::{self as keys, BrainSetup, Claim};
use zenoh::query::{ConsolidationMode, QueryTarget};

/// Retry of a dropped connection: first after this many ms, then twice as long each time up to
/// [`RECONNECT_MAX_MS`].
const RECONNECT_INIT_MS: u64 = 200;
const RECONNECT_MAX_MS: u64 = 1000;

/// The error reply zenoh itself gives a query that got no final answer before its timeout (a
/// server busy for longer, a peer that has stopped): not the server's word, so a claim is sent again.
const QUERY_TIMEOUT: &str = "Timeout";

/// A client-mode Zenoh config for `connect`, multicast scouting off. A connection that drops
/// (the server or a router in between restarted) is retried by zenoh itself, every
/// 0.2 s at first and at least every second, until it is back.
pub fn client_config(connect: &[String]) -> Result<zenoh::Config, RemoteError> {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| {
        c.insert_json5(k, &v)
            .map_err(|e| RemoteError::Config(format!("{k}: {e}")))
    };
    set("mode", "\"client\"".into())?;
    set("connect/endpoints", serde_json::json!(connect).to_string())?;
    set(
        "connect/retry",
        serde_json::json!({
            "period_init_ms": RECONNECT_INIT_MS,
            "period_max_ms": RECONNECT_MAX_MS,
            "period_increase_factor": 2.0,
        })
        .to_string(),
    )?;
    set("scouting/multicast/enabled", "false".into())?;
    Ok(c)
}

/// Open a client session, retrying until something listens.
pub async fn connect(cfg: &AttachConfig) -> Result<zenoh::Session, RemoteError> {
    loop {
        match zenoh::open(client_config(&cfg.connect)?).await {
            Ok(s) => return Ok(s),
            Err(e) => {
                tracing::info!("connecting to {:?}: {e}; retrying", cfg.connect);
                tokio::time::sleep(cfg.retry).await;
            }
        }
    }
}

/// A fresh key share for one claim, its secret from the operating system's random source.
fn fresh_share() -> Result<KeyShare, RemoteError> {
    use rand_core::TryRngCore;
    let mut secret = [0u8; 32];
    rand_core::OsRng
        .try_fill_bytes(&mut secret)
        .map_err(|e| RemoteError::Zenoh(format!("no random source for a key share: {e}")))?;
    let share = KeyShare::from_secret(secret);
    secret.fill(0);
    Ok(share)
}

/// What an accepted claim gives: the robots' setups, and the brain's lease key.
#[derive(Debug)]
pub struct Claimed {
    pub setups: Vec<BrainSetup>,
    pub lease_key: String,
}

/// Claim the robots of `cfg` as brain `brain` (a signed query; only a signed reply counts),
/// retrying until the session exists. `lease_key`: the key of this brain's earlier claim, when
/// it claims again (the claim is signed with it too, docs/PROTOCOL.md "Lease keys"). Returns
/// the robots' setups and the lease key from now on (the same one, if the server kept it).
pub async fn claim(
    z: &zenoh::Session,
    cfg: &AttachConfig,
    brain: &str,
    lease_key: Option<&str>,
) -> Result<Claimed, RemoteError> {
    let key = keys::claim_key(&cfg.session);
    let share = fresh_share()?;
    let request = serde_json::to_string(&Claim {
        protocol_version: PROTOCOL_VERSION,
        session: cfg.session.clone(),
        brain: brain.to_string(),
        robots: if cfg.all {
            Vec::new()
        } else {
            cfg.robots.clone()
        },
        all: cfg.all,
        take_over: cfg.take_over,
        tick_encoding: cfg.tick_encoding,
        key_share: share.public().to_string(),
    })
    .map_err(zerr)?;
    let mut sig = attach::sign(
        &cfg.key,
        Kind::Claim,
        &cfg.session,
        brain,
        request.as_bytes(),
    );
    if let Some(lease) = lease_key {
        sig.push(' ');
        sig.push_str(&attach::sign(
            lease,
            Kind::Claim,
            &cfg.session,
            brain,
            request.as_bytes(),
        ));
    }
    loop {
        let replies = z
            .get(&key)
            .payload(request.clone())
            .attachment(sig.clone())
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(zerr)?;
        let mut refusal = None;
        while let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    let bytes = sample.payload().to_bytes();
                    let signed = sample.attachment().map(|a| a.to_bytes().into_owned());
                    if let Err(e) = attach::verify(
                        &cfg.key,
                        Kind::ClaimReply,
                        &cfg.session,
                        brain,
                        &bytes,
                        signed.as_deref(),
                    ) {
                        tracing::warn!("a claim reply was ignored: {e}");
                        continue;
                    }
                    let version = serde_json::from_slice::<serde_json::Value>(&bytes)
                        .ok()
                        .and_then(|v| v["protocol_version"].as_u64());
                    if let Some(v) = version.filter(|v| *v != u64::from(PROTOCOL_VERSION)) {
                        return Err(RemoteError::Version {
                            server: u32::try_from(v).unwrap_or(u32::MAX),
                            ours: PROTOCOL_VERSION,
                        });
                    }
                    let r = swarmstep_proto::decode::claim_reply(&bytes)
                        .map_err(|e| RemoteError::Zenoh(format!("claim reply refused: {e}")))?;
                    if let Some(x) = r.refused {
                        return Err(RemoteError::Refused {
                            code: x.code,
                            message: x.message,
                        });
                    }
                    tracing::debug!(
                        "claim accepted; tick queries come as {}",
                        r.tick_encoding.name()
                    );
                    let lease_key = match (&r.key_share, lease_key) {
                        (Some(theirs), _) => share
                            .agree(
                                theirs,
                                &cfg.key,
                                &cfg.session,
                                brain,
                                share.public(),
                                theirs,
                            )
                            .map_err(|e| {
                                RemoteError::Zenoh(format!("the claim reply's lease key: {e}"))
                            })?,
                        (None, Some(kept)) => kept.to_string(),
                        (None, None) => {
                            return Err(RemoteError::Zenoh(
                                "the claim reply carries no key_share for a first claim (docs/PROTOCOL.md, \"Lease keys\")".into(),
                            ));
                        }
                    };
                    return Ok(Claimed {
                        setups: r.setups,
                        lease_key,
                    });
                }
                Err(e) => {
                    let message = e.payload().try_to_string().unwrap_or_default().into_owned();
                    // No answer before the query's timeout is not the server's word: ask again.
                    if message != QUERY_TIMEOUT {
                        refusal = Some(message);
                    }
                }
            }
        }
        if let Some(message) = refusal {
            // Unsigned: the server could not check our key, or we speak another version.
            return Err(RemoteError::WrongKey(message));
        }
        tracing::info!("no session {} answers {key} yet; retrying", cfg.session);
        tokio::time::sleep(cfg.retry).await;
    }
}

/// The Zenoh ids of the routers and peers this client is connected to now, sorted. A restarted
/// server is a new Zenoh process with a new id.
pub(super) async fn links(z: &zenoh::Session) -> Vec<String> {
    let info = z.info();
    let mut ids: Vec<String> = info.routers_zid().await.map(|id| id.to_string()).collect();
    ids.extend(info.peers_zid().await.map(|id| id.to_string()));
    ids.sort();
    ids
}

/// Whether the session's liveliness token is there now.
pub(super) async fn session_alive(z: &zenoh::Session, session: &str) -> bool {
    match z
        .liveliness()
        .get(keys::session_alive_key(session))
        .timeout(Duration::from_secs(1))
        .await
    {
        Ok(replies) => {
            while let Ok(r) = replies.recv_async().await {
                if r.result().is_ok() {
                    return true;
                }
            }
            false
        }
        Err(_) => false,
    }
}
