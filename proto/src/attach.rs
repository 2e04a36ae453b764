//! Signatures (docs/PROTOCOL.md, "Attach keys and signatures"): every message between the server
//! and a remote brain carries an HMAC-SHA256 signature — a claim and its reply under the
//! session's attach key, every other message under the brain's lease key ([`crate::lease`]) —
//! so that a Zenoh peer without the attach key can neither drive a robot nor feed a brain
//! frames, and one with only the attach key cannot answer as another brain.
//!
//! The signature of a message is `HMAC-SHA256(key, "<kind> <session>/<brain>\n" + body)` in
//! lowercase hex, sent as the Zenoh attachment of the query or reply. `key` is the key's text
//! as UTF-8, `kind` names the message and its direction ([`Kind`]), `brain` is the brain
//! process's id, and `body` is the payload's bytes exactly as sent (for a state query: its
//! parameters, e.g. `what=digest`). The kind and the brain are signed along with the body so that
//! a signed message cannot be replayed as another kind of message, in the other direction or for
//! another brain.

use hmac::{Hmac, Mac};
use sha2::Sha256;

/// What a signed message is, and which way it goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Brain → server: a claim of robots ([`crate::remote::Claim`]).
    Claim,
    /// Server → brain: the answer to a claim ([`crate::remote::ClaimReply`]).
    ClaimReply,
    /// Server → brain: a lease query ([`crate::remote::LeaseQuery`]).
    Lease,
    /// Brain → server: the answer to a lease query ([`crate::remote::LeaseAnswer`]).
    LeaseReply,
    /// Server → brain: a tick query's payload ([`crate::remote::FrameBatch`]).
    Frame,
    /// Brain → server: the reply to a tick query ([`crate::remote::CommandBatch`]).
    Command,
    /// Server → brain: a state query's parameters (`what=digest`, `what=snapshot;robot=r1`).
    State,
    /// Brain → server: the reply to a state query.
    StateReply,
    /// Server → brain: the replies of a tick the server refused ([`crate::remote::Rejection`]).
    Rejection,
}

impl Kind {
    /// The word that starts the signed text.
    pub fn label(self) -> &'static str {
        match self {
            Kind::Claim => "claim",
            Kind::ClaimReply => "claim-reply",
            Kind::Lease => "lease",
            Kind::LeaseReply => "lease-reply",
            Kind::Frame => "frame",
            Kind::Command => "command",
            Kind::State => "state",
            Kind::StateReply => "state-reply",
            Kind::Rejection => "rejection",
        }
    }
}

/// Why a signature was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SignatureError {
    #[error("it carries no signature (no attachment)")]
    Missing,
    #[error("its signature does not match the key it must be signed with")]
    Wrong,
}

fn mac(key: &str, kind: Kind, session: &str, brain: &str, body: &[u8]) -> Hmac<Sha256> {
    // HMAC takes a key of any length.
    let mut m = <Hmac<Sha256> as Mac>::new_from_slice(key.as_bytes())
        .unwrap_or_else(|_| unreachable!("HMAC accepts keys of any length"));
    m.update(kind.label().as_bytes());
    m.update(b" ");
    m.update(session.as_bytes());
    m.update(b"/");
    m.update(brain.as_bytes());
    m.update(b"\n");
    m.update(body);
    m
}

/// The signature of `body`, sent as `kind` between `session` and its brain `brain`: 64
/// lowercase hex digits.
pub fn sign(key: &str, kind: Kind, session: &str, brain: &str, body: &[u8]) -> String {
    hex::encode(mac(key, kind, session, brain, body).finalize().into_bytes())
}

/// Check `signature` (the message's Zenoh attachment, hex) against `body`, in constant time.
pub fn verify(
    key: &str,
    kind: Kind,
    session: &str,
    brain: &str,
    body: &[u8],
    signature: Option<&[u8]>,
) -> Result<(), SignatureError> {
    let signature = signature.ok_or(SignatureError::Missing)?;
    let text = std::str::from_utf8(signature).map_err(|_| SignatureError::Wrong)?;
    let tag = hex::decode(text.trim()).map_err(|_| SignatureError::Wrong)?;
    mac(key, kind, session, brain, body)
        .verify_slice(&tag)
        .map_err(|_| SignatureError::Wrong)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_sha256_matches_rfc_4231() {
        // Test case 2 of RFC 4231, through the same primitive `sign` uses.
        let mut m = <Hmac<Sha256> as Mac>::new_from_slice(b"Jefe").expect("key");
        m.update(b"what do ya want for nothing?");
        assert_eq!(
            hex::encode(m.finalize().into_bytes()),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn a_signature_binds_key_kind_robot_and_body() {
        let key = "00112233445566778899aabbccddeeff";
        let body = br#"{"tick":3}"#;
        let sig = sign(key, Kind::Command, "s1", "r1", body);
        assert_eq!(sig.len(), 64);
        assert_eq!(
            sig,
            // HMAC-SHA256(key, "command s1/r1\n{\"tick\":3}"), as any HMAC library computes it.
            hex::encode({
                let mut m = <Hmac<Sha256> as Mac>::new_from_slice(key.as_bytes()).expect("key");
                m.update(b"command s1/r1\n{\"tick\":3}");
                m.finalize().into_bytes()
            })
        );
        let ok = |k: &str, kind, robot: &str, b: &[u8], s: Option<&[u8]>| {
            verify(k, kind, "s1", robot, b, s)
        };
        assert_eq!(
            ok(key, Kind::Command, "r1", body, Some(sig.as_bytes())),
            Ok(())
        );
        let upper = sig.to_uppercase();
        assert_eq!(
            ok(key, Kind::Command, "r1", body, Some(upper.as_bytes())),
            Ok(())
        );
        for (k, kind, robot, b) in [
            (
                "ffeeddccbbaa99887766554433221100",
                Kind::Command,
                "r1",
                &body[..],
            ),
            (key, Kind::Frame, "r1", &body[..]),
            (key, Kind::Command, "r2", &body[..]),
            (key, Kind::Command, "r1", &br#"{"tick":4}"#[..]),
        ] {
            assert_eq!(
                ok(k, kind, robot, b, Some(sig.as_bytes())),
                Err(SignatureError::Wrong)
            );
        }
        assert_eq!(
            ok(key, Kind::Command, "r1", body, None),
            Err(SignatureError::Missing)
        );
        assert_eq!(
            ok(key, Kind::Command, "r1", body, Some(b"not hex")),
            Err(SignatureError::Wrong)
        );
    }
}
