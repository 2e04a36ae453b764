"""Lease keys (docs/PROTOCOL.md, "Lease keys"): the derivation's check value from both sides,
and a Link against a stand-in server over real Zenoh on loopback — a first claim agrees a lease
key, a claim made again carries both signatures, every other message is signed and checked with
the lease key. Needs no swarmstep binary."""

from __future__ import annotations

import hashlib
import hmac
import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import zenoh

import swarmstep
from swarmstep import protocol as p
from swarmstep.errors import DecodeError
from swarmstep.remote import LeaseRequest, Link

PROTOCOL_MD = Path(__file__).resolve().parents[3] / "docs" / "PROTOCOL.md"
# The check value of docs/PROTOCOL.md, "Lease keys" (the secrets and shares of RFC 7748 §6.1).
ATTACH = "00112233445566778899aabbccddeeff"
SESSION = "s1"
BRAIN = "5d41402abc4b2a76b9719d911017c592"
BRAIN_SECRET = "77076d0a7318a57d3c16c17251b26645df4c2f87ebc0992ab177fba51db92c2a"
SERVER_SECRET = "5dab087e624a8a4b79e17f8b83800ee66f3bb1292618b6fd1c2f8b27ff88e0eb"
BRAIN_SHARE = "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a"
SERVER_SHARE = "de9edb7d7b7dc1b4d35b61c2ece435373f8343c85b78674dadfc7e146f882b4f"
LEASE_KEY = "d6705feaf29fa25e505bc048e8da1793665750c81ff1023524a5284792aa0d59"
# A point of order 1 and one of order 8: X25519 with either gives 32 zero bytes.
SMALL_ORDER = [
    "00" * 32,
    "e0eb7a7c3b41b8ae1656e3faf19fc46ada098deb9c32b1fd866205165f49b800",
]


# -- the derivation ----------------------------------------------------------------------------
def test_the_check_value_from_the_brains_side_and_from_the_servers() -> None:
    brain = p.KeyShare(bytes.fromhex(BRAIN_SECRET))
    server = p.KeyShare(bytes.fromhex(SERVER_SECRET))
    assert (brain.public, server.public) == (BRAIN_SHARE, SERVER_SHARE)
    # The brain: its claim's secret and the server's share in the reply.
    assert brain.lease_key(ATTACH, SESSION, BRAIN, SERVER_SHARE) == LEASE_KEY
    # The server: its own secret and the brain's share in the claim; the info names the brain's
    # share first either way.
    shared = server.shared(BRAIN_SHARE)
    assert shared == brain.shared(SERVER_SHARE)
    assert p.derive_lease_key(ATTACH, SESSION, BRAIN, shared, BRAIN_SHARE, SERVER_SHARE) == (
        LEASE_KEY
    )


def test_the_check_value_is_the_one_the_protocol_gives() -> None:
    assert LEASE_KEY in PROTOCOL_MD.read_text()


def test_the_lease_key_depends_on_the_attach_key_session_brain_and_both_shares() -> None:
    brain = p.KeyShare(bytes.fromhex(BRAIN_SECRET))
    shared = brain.shared(SERVER_SHARE)
    variants = [
        ("ffeeddccbbaa99887766554433221100", SESSION, BRAIN, BRAIN_SHARE, SERVER_SHARE),
        (ATTACH, "s2", BRAIN, BRAIN_SHARE, SERVER_SHARE),
        (ATTACH, SESSION, "0" * 32, BRAIN_SHARE, SERVER_SHARE),
        (ATTACH, SESSION, BRAIN, SERVER_SHARE, BRAIN_SHARE),  # the shares' order matters
    ]
    keys = {p.derive_lease_key(a, s, b, shared, bs, ss) for a, s, b, bs, ss in variants}
    assert LEASE_KEY not in keys and len(keys) == len(variants)
    assert all(p.is_digest(k) for k in keys)  # 64 lowercase hex digits


def test_each_key_share_is_fresh() -> None:
    shares = {p.KeyShare().public for _ in range(8)}
    assert len(shares) == 8 and all(p.is_key_share(s) for s in shares)


@pytest.mark.parametrize("share", SMALL_ORDER)
def test_a_share_that_gives_an_all_zero_secret_is_refused(share: str) -> None:
    with pytest.raises(ValueError, match="all zero"):
        p.KeyShare().shared(share)
    with pytest.raises(ValueError, match="all zero"):
        p.KeyShare().lease_key(ATTACH, SESSION, BRAIN, share)


@pytest.mark.parametrize("share", ["", "ab" * 31, "AB" * 32, "zz" * 32, SERVER_SHARE + "00"])
def test_a_share_that_is_not_64_lowercase_hex_digits_is_refused(share: str) -> None:
    with pytest.raises(ValueError, match="64 lowercase hex digits"):
        p.KeyShare().shared(share)


def test_the_claim_carries_its_share_and_the_reply_the_servers() -> None:
    claim = json.loads(p.claim(SESSION, BRAIN, ["r1"], False, BRAIN_SHARE))
    assert claim["key_share"] == BRAIN_SHARE and claim["protocol_version"] == 4
    reply = {"protocol_version": 4, "session": SESSION, "brain": BRAIN, "setups": []}
    assert p.ClaimReply.from_json(reply, SESSION, BRAIN).key_share is None
    reply["key_share"] = SERVER_SHARE
    assert p.ClaimReply.from_json(reply, SESSION, BRAIN).key_share == SERVER_SHARE
    reply["key_share"] = SERVER_SHARE.upper()
    with pytest.raises(DecodeError, match=r"claim reply\.key_share"):
        p.ClaimReply.from_json(reply, SESSION, BRAIN)


# -- a Link against a stand-in server ----------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def sign(key: str, kind: str, brain: str, body: bytes) -> str:
    """The protocol's signature, written out (not :class:`swarmstep.protocol.Signer`)."""
    text = f"{kind} {SESSION}/{brain}\n".encode() + body
    return hmac.new(key.encode(), text, hashlib.sha256).hexdigest()


@dataclass
class Claim:
    """A claim the stand-in got: its body and its attachment."""

    body: dict[str, Any]
    attachment: str


@dataclass
class Known:
    """What the stand-in knows of one brain: its lease key and the claim that agreed it."""

    lease_key: str
    brain_share: str
    server_share: str


@dataclass
class StandIn:
    """A server of the claim side of docs/PROTOCOL.md (version 4), enough to test a Link: it
    accepts every claim of session s1, agrees lease keys as the protocol says, and sends lease
    queries and rejections signed with a key of the test's choosing.

    ``answer`` decides what a claim gets: ``"accept"`` (as the protocol says), ``"timeout"``
    (zenoh's error reply ``Timeout``: the brain sends the same claim again), ``"no-share"`` (an
    accepted reply without ``key_share`` even to a first claim), ``"zero-share"`` (a share of
    small order).

    ``lease_first``, when set, is sent as a lease query signed with a newly agreed key before the
    claim's reply goes out (a server that restarted and sees the brain's token at once); its
    replies land in ``early``."""

    z: zenoh.Session
    endpoint: str
    claims: list[Claim] = field(default_factory=list)
    brains: dict[str, Known] = field(default_factory=dict)
    answers: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    lease_first: bytes | None = None
    early: list[zenoh.Reply] = field(default_factory=list)

    def on_claim(self, query: zenoh.Query) -> None:
        body = query.payload.to_bytes() if query.payload is not None else b""
        attachment = query.attachment.to_string() if query.attachment is not None else ""
        claim = json.loads(body)
        brain = claim["brain"]
        with self.lock:
            self.claims.append(Claim(claim, attachment))
            answer = self.answers.pop(0) if self.answers else "accept"
        try:
            if answer == "timeout":
                query.reply_err("Timeout")
                return
            signatures = attachment.split(" ")
            if not hmac.compare_digest(signatures[0], sign(ATTACH, p.CLAIM, brain, body)):
                query.reply_err(f"wrong attach key for session {SESSION}")
                return
            reply: dict[str, Any] = {
                "protocol_version": 4, "session": SESSION, "brain": brain,
                "setups": [{"robot": r, "index": i, "seed": 7, "colours": ["blue"], "brain": {},
                            "tick": 0} for i, r in enumerate(claim["robots"])],
            }  # fmt: skip
            known = self.brains.get(brain)
            if known is not None and answer == "accept":
                by_lease = len(signatures) == 2 and hmac.compare_digest(
                    signatures[1], sign(known.lease_key, p.CLAIM, brain, body)
                )
                if claim["key_share"] == known.brain_share:
                    reply["key_share"] = known.server_share  # a retry of the agreeing claim
                elif not by_lease:
                    reply["setups"] = []
                    reply["refused"] = {"code": "bad_claim", "message": "not this brain's"}
            elif answer == "zero-share":
                reply["key_share"] = SMALL_ORDER[1]
            elif answer == "accept":
                server = p.KeyShare()
                shared = server.shared(claim["key_share"])
                key = p.derive_lease_key(
                    ATTACH, SESSION, brain, shared, claim["key_share"], server.public
                )
                self.brains[brain] = Known(key, claim["key_share"], server.public)
                reply["key_share"] = server.public
                if self.lease_first is not None:
                    body, self.lease_first = self.lease_first, None
                    early = threading.Thread(
                        target=lambda: self.early.extend(
                            self.ask(p.lease_key(SESSION, brain), p.LEASE, brain, key, body)
                        )
                    )
                    early.start()
                    time.sleep(0.1)  # the query goes out first
            payload = p.encode(reply)
            query.reply(
                query.key_expr, payload, attachment=sign(ATTACH, p.CLAIM_REPLY, brain, payload)
            )
        finally:
            query.drop()  # type: ignore[no-untyped-call]

    def restart(self) -> None:
        """Forget every brain's lease key, as a server process that restarted."""
        self.brains.clear()

    def ask(self, key_expr: str, kind: str, brain: str, key: str, body: bytes) -> list[zenoh.Reply]:
        """Send a query signed as ``kind`` with ``key`` until some queryable answers it (the
        brain's declarations take a moment to reach this peer)."""
        deadline = time.monotonic() + 10
        while True:
            replies = list(
                self.z.get(key_expr, payload=body, attachment=sign(key, kind, brain, body),
                           timeout=2.0)
            )  # fmt: skip
            if replies or time.monotonic() > deadline:
                return replies
            time.sleep(0.05)


@pytest.fixture()
def stand_in() -> Iterator[StandIn]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "peer",
                "listen": {"endpoints": [endpoint]},
                "scouting": {"multicast": {"enabled": False}},
            }
        )
    )
    z = zenoh.open(config)
    server = StandIn(z, endpoint)
    queryable = z.declare_queryable(p.claim_key(SESSION), server.on_claim)
    try:
        yield server
    finally:
        queryable.undeclare()  # type: ignore[no-untyped-call]
        z.close()  # type: ignore[no-untyped-call]


@pytest.fixture()
def link(stand_in: StandIn) -> Iterator[Link]:
    made = Link(stand_in.endpoint, SESSION, ATTACH, give_up=10)
    try:
        yield made
    finally:
        made.close()


def lease_query(brain: str, challenge: str) -> bytes:
    """A lease query of r1 (epoch 1) for ``brain``."""
    return p.encode(
        {"protocol_version": 4, "session": SESSION, "brain": brain, "challenge": challenge,
         "reason": "attach", "leases": [{"robot": "r1", "epoch": 1, "setup": None}]}
    )  # fmt: skip


def wait_for(what: Callable[[], bool], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not what():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_a_first_claim_agrees_the_lease_key_of_both_sides(stand_in: StandIn, link: Link) -> None:
    stand_in.answers = ["timeout", "timeout"]  # the same claim goes out three times
    setups = link.claim(["r1", "r2"])
    assert [s.robot for s in setups] == ["r1", "r2"]
    assert len(stand_in.claims) == 3
    first = stand_in.claims[0]
    assert all(c.body == first.body and c.attachment == first.attachment for c in stand_in.claims)
    assert p.is_key_share(first.body["key_share"]) and first.body["protocol_version"] == 4
    # A first claim: the attach key's signature alone.
    assert first.attachment == sign(ATTACH, p.CLAIM, link.brain, p.encode(first.body))
    agreed = stand_in.brains[link.brain].lease_key
    assert link.lease_signer is not None
    assert link.lease_signer.sign(p.FRAME, b"x") == sign(agreed, p.FRAME, link.brain, b"x")


def test_a_claim_made_again_is_signed_with_both_keys(stand_in: StandIn, link: Link) -> None:
    link.claim(["r1"])
    agreed = stand_in.brains[link.brain].lease_key
    # The server still knows the brain: no key_share in its reply, the key stays.
    link.claim(["r1"])
    again = stand_in.claims[-1]
    body = p.encode(again.body)
    assert again.attachment == (
        sign(ATTACH, p.CLAIM, link.brain, body) + " " + sign(agreed, p.CLAIM, link.brain, body)
    )
    assert again.body["key_share"] != stand_in.claims[0].body["key_share"]  # fresh per claim
    assert stand_in.brains[link.brain].lease_key == agreed
    assert link.lease_signer is not None
    assert link.lease_signer.sign(p.LEASE, b"x") == sign(agreed, p.LEASE, link.brain, b"x")
    # The server restarted: it checks the first signature and agrees a new key with this claim.
    stand_in.restart()
    link.claim(["r1"])
    renewed = stand_in.brains[link.brain].lease_key
    assert renewed != agreed
    assert stand_in.brains[link.brain].brain_share == stand_in.claims[-1].body["key_share"]
    assert len(stand_in.claims[-1].attachment.split(" ")) == 2
    assert link.lease_signer.sign(p.LEASE, b"x") == sign(renewed, p.LEASE, link.brain, b"x")


def test_a_lease_query_under_the_key_a_claim_is_agreeing_waits_for_its_reply(
    stand_in: StandIn, link: Link
) -> None:
    link.claim(["r1"])
    link.start()
    stand_in.restart()
    b = link.brain
    stand_in.lease_first = lease_query(b, "c2")
    link.claim(["r1"])
    request = link.next(5)
    assert isinstance(request, LeaseRequest) and request.lease.challenge == "c2"
    link.answer_lease(request, ["r1"])
    wait_for(lambda: bool(stand_in.early))
    (answer,) = stand_in.early
    assert answer.ok is not None and link.foreign == 0


def test_a_first_claims_reply_without_a_key_share_is_an_attach_error(
    stand_in: StandIn, link: Link
) -> None:
    stand_in.answers = ["no-share"]
    with pytest.raises(swarmstep.AttachError, match="without a key_share"):
        link.claim(["r1"])
    assert link.lease_signer is None


def test_a_reply_with_a_share_of_small_order_is_an_attach_error(
    stand_in: StandIn, link: Link
) -> None:
    stand_in.answers = ["zero-share"]
    with pytest.raises(swarmstep.AttachError, match="all zero"):
        link.claim(["r1"])
    assert link.lease_signer is None


def test_queries_and_rejections_count_only_under_the_lease_key(
    stand_in: StandIn, link: Link
) -> None:
    link.claim(["r1"])
    agreed = stand_in.brains[link.brain].lease_key
    link.start()
    b = link.brain
    lease = lease_query(b, "c1")
    # Signed with the attach key (a peer that holds it, not the lease): refused, nothing queued.
    (refused,) = stand_in.ask(p.lease_key(SESSION, b), p.LEASE, b, ATTACH, lease)
    assert refused.err is not None
    assert "not signed with this brain's lease key" in refused.err.payload.to_string()
    assert link.foreign == 1 and link.next(0.2) is None

    replies: list[zenoh.Reply] = []
    asking = threading.Thread(
        target=lambda: replies.extend(
            stand_in.ask(p.lease_key(SESSION, b), p.LEASE, b, agreed, lease)
        )
    )
    asking.start()
    request = link.next(10)
    assert isinstance(request, LeaseRequest) and request.lease.challenge == "c1"
    link.answer_lease(request, ["r1"])
    asking.join(10)
    (answer,) = replies
    assert answer.ok is not None and answer.ok.attachment is not None
    body = answer.ok.payload.to_bytes()
    assert answer.ok.attachment.to_string() == sign(agreed, p.LEASE_REPLY, b, body)
    assert json.loads(body)["answer"] == "c1"

    # State queries: the signature is over the parameters.
    (refused,) = stand_in.ask(
        p.state_key(SESSION, b) + "?what=digest", p.STATE, b, ATTACH, b"what=digest"
    )
    assert refused.err is not None and "lease key" in refused.err.payload.to_string()
    assert link.foreign == 2

    rejection = p.encode(
        {"protocol_version": 4, "session": SESSION, "brain": b, "tick": 3,
         "rejected": [{"robot": "r1", "epoch": 1, "tick": 3, "message": "why"}]}
    )  # fmt: skip
    for key in (ATTACH, agreed):
        stand_in.z.put(
            p.rejected_key(SESSION, b), rejection, attachment=sign(key, "rejection", b, rejection)
        )
    wait_for(lambda: not link.rejections.empty() and link.foreign == 3)
    assert link.rejections.get_nowait().rejected[0].message == "why"
    assert link.rejections.empty()  # the one signed with the attach key is counted as foreign
