//! Lease keys (docs/PROTOCOL.md, "Lease keys"): the key that signs every message between the
//! server and one brain after its claim, agreed by an X25519 exchange (RFC 7748) of the claim's
//! and the claim reply's key shares and derived with HKDF-SHA256 under the attach key, so that a
//! peer that holds the attach key but not the lease cannot answer as the brain.
//!
//! No IO here: the caller draws a [`KeyShare`]'s secret from the operating system's random
//! source and hands it in.

use hkdf::Hkdf;
use sha2::Sha256;
use zeroize::Zeroizing;

/// One side's fresh secret and its public key share (64 lowercase hex digits, as sent).
pub struct KeyShare {
    secret: Zeroizing<[u8; 32]>,
    public: String,
}

impl std::fmt::Debug for KeyShare {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The secret is never printed.
        f.debug_struct("KeyShare")
            .field("public", &self.public)
            .finish_non_exhaustive()
    }
}

/// Why no lease key came of an exchange.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LeaseKeyError {
    #[error("key_share: {0:?} is not an X25519 public key (64 lowercase hex digits)")]
    NotAShare(String),
    #[error(
        "key_share: {0} is a point of small order (the shared secret would be zero); draw a fresh key share"
    )]
    Weak(String),
}

/// Whether `text` is a key share as sent: 64 lowercase hex digits.
pub fn is_key_share(text: &str) -> bool {
    text.len() == 64
        && text
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

fn share_bytes(text: &str) -> Result<[u8; 32], LeaseKeyError> {
    let bad = || LeaseKeyError::NotAShare(text.to_string());
    if !is_key_share(text) {
        return Err(bad());
    }
    let mut out = [0u8; 32];
    hex::decode_to_slice(text, &mut out).map_err(|_| bad())?;
    Ok(out)
}

impl KeyShare {
    /// The share of `secret` (32 bytes from the operating system's random source, used for one
    /// claim only).
    pub fn from_secret(secret: [u8; 32]) -> KeyShare {
        let secret = Zeroizing::new(secret);
        let public = hex::encode(x25519_dalek::x25519(
            *secret,
            x25519_dalek::X25519_BASEPOINT_BYTES,
        ));
        KeyShare { secret, public }
    }

    /// The public key share, as sent in a claim or a claim reply.
    pub fn public(&self) -> &str {
        &self.public
    }

    /// The lease key of `brain` in `session` under `attach_key`, from this side's secret and
    /// the other side's share `theirs`. `brain_share` and `server_share` are the two shares as
    /// sent (one of them is this side's).
    pub fn agree(
        &self,
        theirs: &str,
        attach_key: &str,
        session: &str,
        brain: &str,
        brain_share: &str,
        server_share: &str,
    ) -> Result<String, LeaseKeyError> {
        let point = share_bytes(theirs)?;
        let shared = Zeroizing::new(x25519_dalek::x25519(*self.secret, point));
        if shared.iter().all(|b| *b == 0) {
            return Err(LeaseKeyError::Weak(theirs.to_string()));
        }
        Ok(derive(
            &shared,
            attach_key,
            session,
            brain,
            brain_share,
            server_share,
        ))
    }
}

/// The lease key from the X25519 shared secret `shared`: lowercase hex of HKDF-SHA256 (salt:
/// the attach key's bytes; info: `"swarmstep lease key <session>/<brain>\n" + brain_share +
/// "\n" + server_share`; 32 bytes).
pub fn derive(
    shared: &[u8; 32],
    attach_key: &str,
    session: &str,
    brain: &str,
    brain_share: &str,
    server_share: &str,
) -> String {
    let info = format!("swarmstep lease key {session}/{brain}\n{brain_share}\n{server_share}");
    let mut okm = Zeroizing::new([0u8; 32]);
    Hkdf::<Sha256>::new(Some(attach_key.as_bytes()), shared)
        .expand(info.as_bytes(), okm.as_mut())
        .unwrap_or_else(|_| unreachable!("32 bytes is within HKDF-SHA256's 8160"));
    hex::encode(*okm)
}

/// The two signatures of a claim's attachment: the attach key's, and the lease key's of a brain
/// that claims again (docs/PROTOCOL.md, "Lease keys"), separated by one space.
pub fn claim_signatures(attachment: Option<&[u8]>) -> (Option<&[u8]>, Option<&[u8]>) {
    match attachment {
        None => (None, None),
        Some(a) => match a.iter().position(|b| *b == b' ') {
            Some(i) => (Some(&a[..i]), Some(&a[i + 1..])),
            None => (Some(a), None),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn secret(hex_text: &str) -> [u8; 32] {
        let mut s = [0u8; 32];
        hex::decode_to_slice(hex_text, &mut s).expect("hex");
        s
    }

    const BRAIN_SECRET: &str = "77076d0a7318a57d3c16c17251b26645df4c2f87ebc0992ab177fba51db92c2a";
    const SERVER_SECRET: &str = "5dab087e624a8a4b79e17f8b83800ee66f3bb1292618b6fd1c2f8b27ff88e0eb";
    const BRAIN: &str = "5d41402abc4b2a76b9719d911017c592";
    const ATTACH: &str = "00112233445566778899aabbccddeeff";

    /// RFC 7748 §6.1's exchange, then the derivation of docs/PROTOCOL.md's check value (the
    /// Python package's test computes the same with `cryptography`).
    #[test]
    fn both_sides_derive_the_documented_lease_key() {
        let brain = KeyShare::from_secret(secret(BRAIN_SECRET));
        let server = KeyShare::from_secret(secret(SERVER_SECRET));
        assert_eq!(
            brain.public(),
            "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a"
        );
        assert_eq!(
            server.public(),
            "de9edb7d7b7dc1b4d35b61c2ece435373f8343c85b78674dadfc7e146f882b4f"
        );
        let (b, s) = (brain.public(), server.public());
        let ours = brain
            .agree(s, ATTACH, "s1", BRAIN, b, s)
            .expect("brain side");
        let theirs = server
            .agree(b, ATTACH, "s1", BRAIN, b, s)
            .expect("server side");
        assert_eq!(ours, theirs);
        assert_eq!(
            ours,
            "d6705feaf29fa25e505bc048e8da1793665750c81ff1023524a5284792aa0d59"
        );
        // Another session, brain, attach key or share order is another key.
        for (key, session, id, b2, s2) in [
            ("ffeeddccbbaa99887766554433221100", "s1", BRAIN, b, s),
            (ATTACH, "s2", BRAIN, b, s),
            (ATTACH, "s1", "00000000000000000000000000000000", b, s),
            (ATTACH, "s1", BRAIN, s, b),
        ] {
            assert_ne!(
                brain.agree(s, key, session, id, b2, s2).expect("agree"),
                ours
            );
        }
    }

    #[test]
    fn shares_that_are_not_keys_or_of_small_order_are_refused() {
        let brain = KeyShare::from_secret(secret(BRAIN_SECRET));
        for bad in ["", "zz", &"AB".repeat(32), &"ab".repeat(33)] {
            assert!(matches!(
                brain.agree(bad, ATTACH, "s1", BRAIN, "", ""),
                Err(LeaseKeyError::NotAShare(_))
            ));
        }
        // The zero point and the point of order 8 of RFC 7748's errata give a zero secret.
        for weak in [
            "0000000000000000000000000000000000000000000000000000000000000000",
            "e0eb7a7c3b41b8ae1656e3faf19fc46ada098deb9c32b1fd866205165f49b800",
        ] {
            assert!(matches!(
                brain.agree(weak, ATTACH, "s1", BRAIN, "", ""),
                Err(LeaseKeyError::Weak(_))
            ));
        }
        assert!(!format!("{brain:?}").contains(&BRAIN_SECRET[..16]));
    }

    #[test]
    fn a_claims_attachment_holds_one_or_two_signatures() {
        assert_eq!(claim_signatures(None), (None, None));
        assert_eq!(claim_signatures(Some(b"aa")), (Some(&b"aa"[..]), None));
        assert_eq!(
            claim_signatures(Some(b"aa bb")),
            (Some(&b"aa"[..]), Some(&b"bb"[..]))
        );
    }
}
