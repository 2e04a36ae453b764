//! A SHA-256 hasher over the exact bits of a state: the basis of `state_hash`.

use sha2::{Digest, Sha256};

/// Feeds numbers by their bit patterns, so two states hash equal only if they are bit-identical.
#[derive(Debug, Clone, Default)]
pub struct StateHasher(Sha256);

impl StateHasher {
    pub fn new() -> Self {
        StateHasher(Sha256::new())
    }
    pub fn f64(&mut self, x: f64) {
        self.0.update(x.to_bits().to_le_bytes());
    }
    pub fn f32(&mut self, x: f32) {
        self.0.update(x.to_bits().to_le_bytes());
    }
    pub fn u64(&mut self, x: u64) {
        self.0.update(x.to_le_bytes());
    }
    pub fn bool(&mut self, x: bool) {
        self.0.update([x as u8]);
    }
    pub fn bytes(&mut self, b: &[u8]) {
        self.u64(b.len() as u64);
        self.0.update(b);
    }
    pub fn str(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    /// Hex digest.
    pub fn finish(self) -> String {
        hex::encode(self.0.finalize())
    }
}
