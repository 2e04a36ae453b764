"""The motor noise stream (`swarmstep.brains.noise`): ChaCha8 as rand_chacha draws it."""

from __future__ import annotations

from swarmstep.brains.noise import ChaCha8, noise_rng, uniform_pm1


def test_chacha8_keystream_matches_the_published_vector() -> None:
    # ChaCha8, all-zero key and nonce, block 0 (the original ChaCha test vectors).
    rng = ChaCha8(bytes(32))
    words = [rng.next_u32() for _ in range(16)]
    got = b"".join(w.to_bytes(4, "little") for w in words).hex()
    assert got == (
        "3e00ef2f895f40d67f5bb8e81f09a5a12c840ec3ce9a7f3b181be188ef711a1e"
        "984ce172b9216f419f445367456d5619314a42a3da86b001387bfdb80e0cfe42"
    )


def test_next_u64_joins_low_word_first_and_uniform_is_in_range() -> None:
    a, b = ChaCha8(bytes(32)), ChaCha8(bytes(32))
    lo, hi = a.next_u32(), a.next_u32()
    assert b.next_u64() == (hi << 32) | lo
    rng = noise_rng(7, "r1")
    xs = [uniform_pm1(rng) for _ in range(1000)]
    assert all(-1.0 <= x < 1.0 for x in xs) and min(xs) < -0.9 and max(xs) > 0.9
    assert rng.word_pos == 2000
    # Keyed by the robot's name as well as the seed.
    assert uniform_pm1(noise_rng(7, "r1")) != uniform_pm1(noise_rng(7, "r2"))
