"""One brain process's Zenoh side (docs/PROTOCOL.md, version 4): claim, queryables, token.

A :class:`Link` claims robots (signed with the session's attach key, agreeing the brain's lease
key with the server), declares the brain's three queryables, its subscriber to the server's
rejections and its liveliness token, checks every query's signature under the lease key in
Zenoh's callback (an unsigned or wrongly signed query gets ``reply_err`` there and goes no
further) and hands the valid ones to its owner as typed requests through a queue, in arrival
order. The owner — :func:`swarmstep.serve`, or an environment of ``swarmstep.gym`` — answers
them with :meth:`Link.answer_lease`, :meth:`Link.answer_tick` and :meth:`Link.answer_state`.
Invariants: every reply is signed over the exact bytes sent, with the lease key; each query is
answered at most once and then dropped (finalised).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import secrets
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import zenoh

from . import _process
from . import protocol as p
from .errors import AttachError, ClaimRefused, DecodeError, SwarmstepError

log = logging.getLogger("swarmstep.remote")
T = TypeVar("T")

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
# How long the session's token may be missing, while connected, before the session is taken for
# ended (a router restarting in between takes about a second).
SESSION_GRACE = 3.0
RETRY = 0.2
# The error reply zenoh itself gives a query that got no final answer before its timeout (a
# server busy for longer, a peer that has stopped): not the server's word; the claim is sent again.
QUERY_TIMEOUT = "Timeout"
# How long a query that does not verify under the lease key waits, while a claim is in flight,
# for that claim's reply to bring a new key (a server that restarted agrees one and may send its
# lease query before this brain has read the reply).
CLAIM_SETTLE = 0.5


# Replies the server may refuse in a row (each said at once, with the server's reason) before a
# brain gives up: a brain whose every answer is refused would otherwise hold its session for ever.
MAX_REJECTIONS = 10


class RepliesRefused(SwarmstepError):
    """The server refused :data:`MAX_REJECTIONS` replies of this brain in a row; ``message`` is
    the server's reason for the last one."""

    def __init__(self, count: int, message: str) -> None:
        self.count = count
        self.message = message
        super().__init__(
            f"the server refused {count} replies of this brain in a row; the last: {message}"
        )


def default_connect() -> str:
    """The Zenoh endpoint of the server: ``$SWARMSTEP_ZENOH``, else the server's default."""
    return os.environ.get("SWARMSTEP_ZENOH") or DEFAULT_CONNECT


def client_config(endpoints: Sequence[str]) -> zenoh.Config:
    """A client-mode session to `endpoints`, multicast scouting off, reconnecting by itself."""
    config: zenoh.Config = zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "client",
                "connect": {
                    "endpoints": list(endpoints),
                    "retry": {
                        "period_init_ms": 200,
                        "period_max_ms": 1000,
                        "period_increase_factor": 2.0,
                    },
                },
                "scouting": {"multicast": {"enabled": False}},
            }
        )
    )
    return config


def open_session(endpoints: Sequence[str], give_up: float) -> zenoh.Session:
    """Open a client session; a client fails at once while nothing listens, so retry for up to
    `give_up` seconds."""
    _process.zenoh_opening()
    start = time.monotonic()
    while True:
        try:
            return zenoh.open(client_config(endpoints))
        except zenoh.ZError as e:
            if time.monotonic() - start > give_up:
                raise AttachError(f"cannot connect to {', '.join(endpoints)}: {e}") from e
            time.sleep(RETRY)


@dataclass
class LeaseRequest:
    """A lease query to answer with :meth:`Link.answer_lease`."""

    query: zenoh.Query
    lease: p.LeaseQuery


@dataclass
class TickRequest:
    """A tick query to answer with :meth:`Link.answer_tick`."""

    query: zenoh.Query
    tick: p.TickQuery


@dataclass
class StateRequest:
    """A state query to answer with :meth:`Link.answer_state`."""

    query: zenoh.Query
    state: p.StateQuery


Request = LeaseRequest | TickRequest | StateRequest


class Link:
    """A brain's presence in one session: one brain id, one Zenoh session, its queryables.

    ``key`` is the session's attach key: it signs the claims and checks the claim replies. The
    first accepted claim agrees the brain's lease key with the server (:attr:`lease_signer`),
    which signs and checks every other message from then on and is kept for as long as the link
    lives (a server that restarted agrees a new one when the brain claims again).

    ``lease_handler``, when given, answers lease queries inside Zenoh's callback instead of
    queueing them (for an owner that may be blocked in an HTTP call while the server asks).
    """

    def __init__(
        self,
        connect: str | Sequence[str],
        session: str,
        key: str,
        *,
        brain_id: str | None = None,
        give_up: float = 60.0,
        session_grace: float = SESSION_GRACE,
        lease_handler: Callable[[LeaseRequest], None] | None = None,
    ) -> None:
        if not key:
            raise AttachError(
                "no attach key: give the session's attach_key (POST /v1/sessions answers it)"
            )
        self.endpoints = [connect] if isinstance(connect, str) else list(connect)
        self.session = session
        self.brain = brain_id or secrets.token_hex(16)
        if not p.is_brain_id(self.brain):
            raise ValueError(f"brain id {self.brain!r} is not 32 lowercase hex digits")
        self._attach_key = key
        #: Signs claims and checks claim replies: the session's attach key.
        self.attach_signer = p.Signer(key, session, self.brain)
        #: Signs and checks every other message: the lease key, from the first accepted claim
        #: on (``None`` before). Replaced as a whole, never changed in place, so Zenoh's
        #: callbacks read one key or the other, not a mix.
        self.lease_signer: p.Signer | None = None
        # Clear while a claim is in flight.
        self._claim_settled = threading.Event()
        self._claim_settled.set()
        self.give_up = give_up
        self.session_grace = session_grace
        self.requests: queue.Queue[Request] = queue.Queue()
        #: The server's rejections of this brain's replies (signed, decoded), in arrival order:
        #: nothing to answer, but their reasons are for the user.
        self.rejections: queue.Queue[p.Rejection] = queue.Queue()
        self._lease_handler = lease_handler
        self._z: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._token: Any = None
        self._gone = threading.Event()
        #: Set when the session's token comes back after it went (the server restarted, or the
        #: link to it): the owner claims its robots again, which a server that still knows this
        #: brain accepts with the same leases.
        self.returned = threading.Event()
        self._missing_since: float | None = None
        #: Whom this client was connected to when last looked at.
        self._linked: list[str] = []
        #: Signed queries refused because they did not decode (wrong session, version, shape).
        self.undecodable = 0
        #: Queries refused for a missing or wrong signature.
        self.foreign = 0

    # -- lifecycle ---------------------------------------------------------------------------
    def open(self) -> None:
        if self._z is None:
            self._z = open_session(self.endpoints, self.give_up)

    @property
    def z(self) -> zenoh.Session:
        if self._z is None:
            raise RuntimeError("the link is not open")
        return self._z

    def claim(self, robots: Sequence[str] | None, take_over: bool = False) -> list[p.Setup]:
        """Claim ``robots`` (``None``: every remote robot) until the session answers: the setups,
        or ClaimRefused / AttachError with the server's words.

        The claim is built once, with a fresh key share, and sent again as it is until an answer
        comes. A brain that holds a lease key signs it with both keys (the attach key's
        signature, one space, the lease key's). An accepted reply with the server's key share
        gives the brain its new lease key; one without keeps the current key, and is an
        AttachError for a brain that has none yet."""
        self.open()
        share = p.KeyShare()
        payload = p.claim(self.session, self.brain, robots, take_over, share.public)
        signature = self.attach_signer.sign(p.CLAIM, payload)
        held = self.lease_signer
        if held is not None:
            signature += " " + held.sign(p.CLAIM, payload)
        self._claim_settled.clear()
        try:
            return self._claim(payload, signature, share)
        finally:
            self._claim_settled.set()

    def _claim(self, payload: bytes, signature: str, share: p.KeyShare) -> list[p.Setup]:
        """Send the claim until the session answers (:meth:`claim`)."""
        start = time.monotonic()
        while True:
            replies = self.z.get(
                p.claim_key(self.session),
                payload=payload,
                attachment=signature,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
                timeout=2.0,
            )
            error = None
            for reply in replies:
                if reply.ok is None:
                    message = reply.err.payload.to_string() if reply.err is not None else "error"
                    if message != QUERY_TIMEOUT:  # no answer in time is not a refusal: ask again
                        error = message
                    continue
                body = reply.ok.payload.to_bytes()
                attachment = reply.ok.attachment
                if not self.attach_signer.valid(
                    p.CLAIM_REPLY, body, attachment.to_bytes() if attachment else None
                ):
                    continue  # not the server's
                answer = p.ClaimReply.from_json(
                    p.decode_json(body, "claim reply"), self.session, self.brain
                )
                if answer.refused_code is not None:
                    raise ClaimRefused(answer.refused_code, answer.refused_message or "")
                self._agree(share, answer.key_share)
                return answer.setups
            if error is not None:
                # "wrong attach key for session …", or another protocol version.
                raise AttachError(error)
            if time.monotonic() - start > self.give_up:
                raise AttachError(
                    f"no session {self.session} answers {p.claim_key(self.session)} at "
                    f"{', '.join(self.endpoints)}"
                )
            time.sleep(RETRY)

    def _agree(self, share: p.KeyShare, server_share: str | None) -> None:
        """Take the lease key an accepted claim agreed: from ``share`` (the claim's) and the
        reply's ``server_share``; no server share keeps the current key."""
        if server_share is None:
            if self.lease_signer is None:
                raise AttachError(
                    f"session {self.session} accepted the claim of brain {self.brain} without a "
                    "key_share: the reply to a first claim must carry the server's key share "
                    f"(protocol version {p.PROTOCOL_VERSION}), so this brain has no lease key"
                )
            return
        try:
            key = share.lease_key(self._attach_key, self.session, self.brain, server_share)
        except ValueError as e:
            raise AttachError(
                f"session {self.session} accepted the claim of brain {self.brain} with a key "
                f"share this brain cannot use: {e}"
            ) from e
        self.lease_signer = p.Signer(key, self.session, self.brain)

    def start(self) -> None:
        """Declare the queryables, then the liveliness token (the server then sends a lease
        query)."""
        z = self.z
        s, b = self.session, self.brain
        self._declared.append(z.declare_queryable(p.lease_key(s, b), self._on_lease))
        self._declared.append(z.declare_queryable(p.tick_key(s, b), self._on_tick))
        self._declared.append(z.declare_queryable(p.state_key(s, b), self._on_state))
        self._declared.append(
            z.liveliness().declare_subscriber(p.session_token_key(s), self._on_session)
        )
        self._declared.append(z.declare_subscriber(p.rejected_key(s, b), self._on_rejected))
        self._token = z.liveliness().declare_token(p.alive_key(s, b))
        self._linked = self._links()

    def detach(self) -> None:
        """Undeclare the token (the server sees the brain go) and the queryables."""
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        for decl in reversed(self._declared):
            decl.undeclare()
        self._declared.clear()
        while True:  # queries still queued: finalise them so the server is not left waiting
            try:
                r = self.requests.get_nowait()
            except queue.Empty:
                break
            finalise(r.query)

    def close(self) -> None:
        self.detach()
        if self._z is not None:
            self._z.close()  # type: ignore[no-untyped-call]
            self._z = None

    def next(self, timeout: float) -> Request | None:
        """The next valid query, or None after `timeout` seconds."""
        try:
            return self.requests.get(timeout=timeout)
        except queue.Empty:
            return None

    # -- the session's token -----------------------------------------------------------------
    def connected(self) -> bool:
        return bool(self._links())

    def _links(self) -> list[str]:
        """The Zenoh ids of the routers and peers this client is connected to, sorted (a
        restarted server is a new Zenoh process with a new id)."""
        info = self.z.info
        return sorted(str(z) for z in [*info.routers_zid(), *info.peers_zid()])

    def session_ended(self) -> bool:
        """Whether the session has ended: its token missing for ``session_grace`` seconds while
        this brain is connected (a dropped connection alone does not end it). A change of whom
        this client is connected to is looked into as if the token had gone, and a token found
        again sets :attr:`returned`: a server killed and started again may leave no sample of
        its token behind."""
        links = self._links()
        if links != self._linked:
            log.debug("connected to %s (was %s)", links, self._linked)
            self._linked = links
            self._gone.set()
        if not self._gone.is_set() or not links:
            self._missing_since = None
            return False
        replies = self.z.liveliness().get(p.session_token_key(self.session), timeout=1.0)
        if any(r.ok is not None for r in replies):
            self._gone.clear()
            self._missing_since = None
            self.returned.set()
            return False
        now = time.monotonic()
        if self._missing_since is None:
            self._missing_since = now
        return now - self._missing_since >= self.session_grace

    def _on_session(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            self._gone.set()
        else:
            if self._gone.is_set():
                self.returned.set()
            self._gone.clear()

    # -- queries in ----------------------------------------------------------------------------
    def _signed(self, query: zenoh.Query, kind: str, body: bytes) -> bool:
        """Whether the query is signed as ``kind`` with the lease key; else it is refused with
        ``reply_err`` and counted in :attr:`foreign`."""
        attachment = query.attachment
        signature = attachment.to_bytes() if attachment else None
        signer = self.lease_signer
        if signer is not None and signer.valid(kind, body, signature):
            return True
        if not self._claim_settled.is_set() and self._claim_settled.wait(CLAIM_SETTLE):
            signer = self.lease_signer  # the claim's reply may have brought a new key
            if signer is not None and signer.valid(kind, body, signature):
                return True
        self.foreign += 1
        _reply_err(query, f"refused: the {kind} query is not signed with this brain's lease key")
        return False

    def _read(
        self, query: zenoh.Query, kind: str, decode: Callable[[Any, str, str], T]
    ) -> T | None:
        """The query's message if it is signed as ``kind`` and decodes; else it is refused."""
        body = _body(query)
        if not self._signed(query, kind, body):
            return None
        try:
            return decode(p.decode_json(body, f"{kind} query"), self.session, self.brain)
        except DecodeError as e:
            self._undecodable(query, e)
            return None

    def _on_lease(self, query: zenoh.Query) -> None:
        lease = self._read(query, p.LEASE, p.LeaseQuery.from_json)
        if lease is None:
            return
        request = LeaseRequest(query, lease)
        if self._lease_handler is None:
            self.requests.put(request)
            return
        try:
            self._lease_handler(request)
        except Exception:
            log.exception("lease handler failed")
            finalise(query)

    def _on_tick(self, query: zenoh.Query) -> None:
        tick = self._read(query, p.FRAME, p.TickQuery.from_json)
        if tick is not None:
            self.requests.put(TickRequest(query, tick))

    def _on_state(self, query: zenoh.Query) -> None:
        text = str(query.parameters)
        if not self._signed(query, p.STATE, text.encode()):
            return
        self.requests.put(StateRequest(query, p.StateQuery.parse(text)))

    def _on_rejected(self, sample: zenoh.Sample) -> None:
        body = sample.payload.to_bytes()
        attachment = sample.attachment
        signer = self.lease_signer
        if signer is None or not signer.valid(
            p.REJECTION, body, attachment.to_bytes() if attachment else None
        ):
            self.foreign += 1
            return  # not the server's word
        try:
            rejection = p.Rejection.from_json(
                p.decode_json(body, "rejection"), self.session, self.brain
            )
        except DecodeError as e:
            self.undecodable += 1
            log.warning("a signed rejection this brain cannot read: %s", e)
            return
        self.rejections.put(rejection)

    def _undecodable(self, query: zenoh.Query, e: DecodeError) -> None:
        # Signed, so the server's, but nothing in it can be answered: say why.
        self.undecodable += 1
        log.warning("a signed query this brain cannot read: %s", e)
        _reply_err(query, f"this brain cannot read the query: {e}")

    # -- answers out ---------------------------------------------------------------------------
    def answer_lease(self, request: LeaseRequest, robots: Sequence[str]) -> None:
        body = p.lease_reply(self.session, self.brain, request.lease.challenge, robots)
        self._reply(request.query, p.lease_key(self.session, self.brain), p.LEASE_REPLY, body)

    def answer_tick(
        self,
        request: TickRequest,
        commands: Sequence[Mapping[str, Any]],
        refused: Sequence[Mapping[str, Any]],
    ) -> None:
        body = p.tick_reply(self.session, self.brain, request.tick.tick, commands, refused)
        self._reply(request.query, p.tick_key(self.session, self.brain), p.COMMAND, body)

    def answer_state(self, request: StateRequest, body: bytes) -> None:
        self._reply(request.query, p.state_key(self.session, self.brain), p.STATE_REPLY, body)

    def _reply(self, query: zenoh.Query, key: str, kind: str, body: bytes) -> None:
        signer = self.lease_signer
        if signer is None:  # only a query signed with the lease key is ever handed out
            finalise(query)
            raise RuntimeError("no lease key: this brain has no accepted claim")
        try:
            query.reply(key, body, attachment=signer.sign(kind, body))
        except zenoh.ZError as e:
            # The query timed out on the server's side meanwhile; it asks again.
            log.debug("reply not sent: %s", e)
        finally:
            finalise(query)


def finalise(query: zenoh.Query) -> None:
    """Drop a query once it is answered (or given up): the server's side then ends at once."""
    query.drop()  # type: ignore[no-untyped-call]


def _body(query: zenoh.Query) -> bytes:
    return query.payload.to_bytes() if query.payload is not None else b""


def _reply_err(query: zenoh.Query, text: str) -> None:
    try:
        query.reply_err(text)
    except zenoh.ZError:
        pass
    finally:
        finalise(query)
