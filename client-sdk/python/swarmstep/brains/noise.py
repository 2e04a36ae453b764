"""The motor noise stream: ChaCha8 exactly as rand_chacha 0.9's `ChaCha8Rng` draws it, keyed
by seed and robot name as client-sdk/src/brain.rs's `noise_rng` keys it, and the uniform draw
in [−1, 1) that `uniform_pm1` makes of one 64-bit word.

Invariant: the same 32-bit words in the same order as the Rust stream, and the same position
(`word_pos`), which the state digests cover.
"""

from __future__ import annotations

import hashlib
import struct

_MASK = 0xFFFFFFFF


def _rotl(x: int, n: int) -> int:
    return ((x << n) | (x >> (32 - n))) & _MASK


def _quarter(s: list[int], a: int, b: int, c: int, d: int) -> None:
    s[a] = (s[a] + s[b]) & _MASK
    s[d] = _rotl(s[d] ^ s[a], 16)
    s[c] = (s[c] + s[d]) & _MASK
    s[b] = _rotl(s[b] ^ s[c], 12)
    s[a] = (s[a] + s[b]) & _MASK
    s[d] = _rotl(s[d] ^ s[a], 8)
    s[c] = (s[c] + s[d]) & _MASK
    s[b] = _rotl(s[b] ^ s[c], 7)


class ChaCha8:
    """The word stream of `rand_chacha::ChaCha8Rng::from_seed(seed)`: ChaCha with 8 rounds, a
    64-bit block counter from 0 and stream 0; `next_u64` joins two consecutive 32-bit words,
    low word first (rand_core's `BlockRng`)."""

    def __init__(self, seed: bytes):
        if len(seed) != 32:
            raise ValueError("ChaCha8 needs a 32-byte seed")
        self.seed = seed
        self._key = list(struct.unpack("<8I", seed))
        self.block = 0
        self._words: list[int] = []
        self.word_pos = 0  # 32-bit words handed out so far

    def _refill(self) -> None:
        c = self.block
        init = [
            0x61707865,
            0x3320646E,
            0x79622D32,
            0x6B206574,
            *self._key,
            c & _MASK,
            c >> 32,
            0,
            0,
        ]
        s = list(init)
        for _ in range(4):
            _quarter(s, 0, 4, 8, 12)
            _quarter(s, 1, 5, 9, 13)
            _quarter(s, 2, 6, 10, 14)
            _quarter(s, 3, 7, 11, 15)
            _quarter(s, 0, 5, 10, 15)
            _quarter(s, 1, 6, 11, 12)
            _quarter(s, 2, 7, 8, 13)
            _quarter(s, 3, 4, 9, 14)
        self._words = [(x + y) & _MASK for x, y in zip(s, init, strict=True)]
        self.block += 1

    def next_u32(self) -> int:
        if not self._words:
            self._refill()
        self.word_pos += 1
        return self._words.pop(0)

    def next_u64(self) -> int:
        lo = self.next_u32()
        return (self.next_u32() << 32) | lo


def noise_rng(seed: int, robot: str) -> ChaCha8:
    """The RNG of a robot's exploration noise (`brain.rs::noise_rng`): keyed by the seed and
    the robot's name."""
    h = hashlib.sha256()
    h.update(b"swarmstep/brain-noise/v1")
    h.update(struct.pack("<Q", seed))
    name = robot.encode()
    h.update(struct.pack("<Q", len(name)))
    h.update(name)
    return ChaCha8(h.digest())


def uniform_pm1(rng: ChaCha8) -> float:
    """Uniform in [−1, 1) from the top 53 bits of one word, exactly as `brain.rs`."""
    x = float(rng.next_u64() >> 11) * (1.0 / float(1 << 53))
    return 2.0 * x - 1.0
