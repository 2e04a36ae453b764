"""The remote-brain wire of docs/PROTOCOL.md (version 4): messages, key expressions, signatures,
lease keys.

Pure: no Zenoh, no IO. Every message a brain receives is decoded here into a typed value that
keeps its JSON as ``raw``; every message a brain sends is built here. Invariant: the bytes that
are signed are the bytes that are sent (``Signer.sign`` over the encoded payload).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from cryptography.hazmat.primitives.kdf.hkdf import HKDF

from . import _decode as d
from .errors import DecodeError

PROTOCOL_VERSION = 4

# The kinds of signed messages (the first word of the signed text).
CLAIM = "claim"
CLAIM_REPLY = "claim-reply"
LEASE = "lease"
LEASE_REPLY = "lease-reply"
FRAME = "frame"
COMMAND = "command"
STATE = "state"
STATE_REPLY = "state-reply"
REJECTION = "rejection"

_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_BRAIN_ID = re.compile(r"^[0-9a-f]{32}$")


# -- key expressions ---------------------------------------------------------------------------
def claim_key(session: str) -> str:
    return f"swarmstep/{session}/claim"


def lease_key(session: str, brain: str) -> str:
    return f"swarmstep/{session}/brain/{brain}/lease"


def tick_key(session: str, brain: str) -> str:
    return f"swarmstep/{session}/brain/{brain}/tick"


def state_key(session: str, brain: str) -> str:
    return f"swarmstep/{session}/brain/{brain}/state"


def alive_key(session: str, brain: str) -> str:
    return f"swarmstep/{session}/brain/{brain}/alive"


def rejected_key(session: str, brain: str) -> str:
    return f"swarmstep/{session}/brain/{brain}/rejected"


def session_token_key(session: str) -> str:
    return f"swarmstep/{session}/session"


def is_brain_id(text: str) -> bool:
    """Whether `text` is a brain id: 32 lowercase hex digits."""
    return bool(_BRAIN_ID.match(text))


def is_digest(text: str) -> bool:
    """Whether `text` is a digest the server accepts: 64 lowercase hex digits."""
    return bool(_HEX64.match(text))


def is_key_share(text: str) -> bool:
    """Whether `text` has the form of a key share: 64 lowercase hex digits."""
    return bool(_HEX64.match(text))


# -- signatures --------------------------------------------------------------------------------
class Signer:
    """HMAC-SHA256 signatures under one key, for one brain id:
    ``hex(HMAC(key, "<kind> <session>/<brain>\\n" + body))``.

    The key is the session's attach key for a claim and its reply, the brain's lease key (see
    :func:`derive_lease_key`) for every other message; either is used as its UTF-8 bytes."""

    def __init__(self, key: str, session: str, brain: str) -> None:
        self._key = key.encode()
        self._scope = f"{session}/{brain}\n".encode()

    def sign(self, kind: str, body: bytes | str) -> str:
        if isinstance(body, str):
            body = body.encode()
        text = kind.encode() + b" " + self._scope + body
        return hmac.new(self._key, text, hashlib.sha256).hexdigest()

    def valid(self, kind: str, body: bytes | str, signature: bytes | str | None) -> bool:
        """Whether `signature` (a Zenoh attachment's bytes) signs `body` as `kind`."""
        if signature is None:
            return False
        if isinstance(signature, str):
            signature = signature.encode()
        return hmac.compare_digest(self.sign(kind, body).encode(), signature.strip().lower())


# -- lease keys --------------------------------------------------------------------------------
class KeyShare:
    """One claim's X25519 key pair (RFC 7748): the public half goes in the claim as its
    ``key_share``; the secret half never leaves this object.

    Made fresh for each claim (``secret`` is for check values only) and kept for every retry of
    that claim, so that the server's share in whichever reply comes combines with it."""

    def __init__(self, secret: bytes | None = None) -> None:
        self._secret = (
            X25519PrivateKey.generate()
            if secret is None
            else X25519PrivateKey.from_private_bytes(secret)
        )
        #: The public key as 64 lowercase hex digits (the claim's ``key_share``).
        self.public = self._secret.public_key().public_bytes_raw().hex()

    def shared(self, other: str) -> bytes:
        """``X25519(own secret, other)``, 32 bytes, for the other side's key share `other`.

        Raises ValueError when `other` is not 64 lowercase hex digits, or the shared secret is
        all zero (`other` is a point of small order: it would make a key anybody can compute).
        """
        if not is_key_share(other):
            raise ValueError(f"key share {other!r} is not 64 lowercase hex digits")
        try:
            shared = self._secret.exchange(X25519PublicKey.from_public_bytes(bytes.fromhex(other)))
        except ValueError as e:  # the library's own refusal of a zero result
            raise ValueError(f"key share {other}: the shared secret is all zero") from e
        if not any(shared):
            raise ValueError(f"key share {other}: the shared secret is all zero")
        return shared

    def lease_key(self, attach_key: str, session: str, brain: str, server_share: str) -> str:
        """A brain's lease key from this, its claim's share, and the server's share in the reply
        (ValueError as :meth:`shared` for a share that cannot be used)."""
        shared = self.shared(server_share)
        return derive_lease_key(attach_key, session, brain, shared, self.public, server_share)


def derive_lease_key(
    attach_key: str, session: str, brain: str, shared: bytes, brain_share: str, server_share: str
) -> str:
    """A brain's lease key, 64 lowercase hex digits (docs/PROTOCOL.md, "Lease keys"):
    ``hex(HKDF-SHA256(salt = attach key, ikm = shared, info = "swarmstep lease key
    <session>/<brain>\\n" + brain_share + "\\n" + server_share, length = 32))``, where `shared`
    is the X25519 secret of the two shares (:meth:`KeyShare.shared`, computed by either side)."""
    info = f"swarmstep lease key {session}/{brain}\n{brain_share}\n{server_share}".encode()
    hkdf = HKDF(algorithm=hashes.SHA256(), length=32, salt=attach_key.encode(), info=info)
    return hkdf.derive(shared).hex()


def encode(message: Mapping[str, Any]) -> bytes:
    """The payload bytes of a message (compact JSON, UTF-8)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def decode_json(body: bytes, where: str) -> dict[str, Any]:
    try:
        value = json.loads(body)
    except (ValueError, UnicodeDecodeError) as e:
        raise DecodeError(where, f"not JSON: {e}") from e
    return d.obj(value, where)


def check_version(o: Mapping[str, Any], where: str) -> None:
    version = o.get("protocol_version")
    if version != PROTOCOL_VERSION:
        raise DecodeError(
            f"{where}.protocol_version",
            f"protocol version {version}, this brain speaks {PROTOCOL_VERSION}",
        )


# -- what the server sends ---------------------------------------------------------------------
@dataclass(frozen=True)
class Setup:
    """What a brain gets for one robot when its claim is accepted, or with a reset's lease.

    ``index``: the robot's place in the session; ``seed``: the seed of the robot's brain (derived
    from the session seed); ``colours``: the order of ``Frame.colours`` and of the ``bias`` a
    brain reports; ``brain``: the parameters of the reference spiking brain (``BrainParams``,
    as ``swarmstep presets --show NAME`` prints them under ``brain``); ``tick``: the session's
    tick when the setup was made (0 after a reset). ``raw`` is the JSON object as sent."""

    robot: str
    index: int
    seed: int
    colours: list[str]
    brain: dict[str, Any]
    tick: int
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_json(cls, value: Any, where: str = "setup") -> Setup:
        o = d.obj(value, where)
        return cls(
            robot=d.req(o, "robot", d.as_str, where),
            index=d.req(o, "index", d.as_int, where),
            seed=d.req(o, "seed", d.as_int, where),
            colours=d.req(o, "colours", d.as_list(d.as_str), where),
            brain=d.req(o, "brain", d.as_json_object, where),
            tick=d.req(o, "tick", d.as_int, where),
            raw=o,
        )


@dataclass(frozen=True)
class ColourSense:
    """What a robot senses of one colour: ``vision`` (left, centre, right camera sector filled by
    the active target of this colour, in [0, 1]) and ``touch`` (the robot reached that target
    during the previous tick, under its left / right front)."""

    colour: str
    vision: tuple[float, float, float]
    touch: tuple[bool, bool]

    @classmethod
    def from_json(cls, value: Any, where: str = "colour") -> ColourSense:
        o = d.obj(value, where)
        vision = d.req(o, "vision", d.as_list(d.as_float), where)
        touch = d.req(o, "touch", d.as_list(d.as_bool), where)
        _length(vision, 3, f"{where}.vision")
        _length(touch, 2, f"{where}.touch")
        return cls(
            colour=d.req(o, "colour", d.as_str, where),
            vision=(vision[0], vision[1], vision[2]),
            touch=(touch[0], touch[1]),
        )


@dataclass(frozen=True)
class Frame:
    """One robot's sensor frame for one tick (docs/PROTOCOL.md, "One tick").

    ``contact``: contact sensors (left, right); ``distance``: proximity (left, right) in [0, 1];
    ``colours``: one :class:`ColourSense` per colour, in the setup's colour order; ``signals``:
    rewards (+) and punishments (−) in [−1, 1] delivered at this tick (apply them after
    integrating the frame); ``epoch``: the lease it is sent under. ``raw`` is the JSON object as
    sent (what a brain written against the wire format reads)."""

    tick: int
    robot: str
    epoch: int
    contact: tuple[bool, bool]
    distance: tuple[float, float]
    colours: list[ColourSense]
    signals: list[float]
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_json(cls, value: Any, where: str = "frame") -> Frame:
        o = d.obj(value, where)
        check_version(o, where)
        contact = d.req(o, "contact", d.as_list(d.as_bool), where)
        distance = d.req(o, "distance", d.as_list(d.as_float), where)
        _length(contact, 2, f"{where}.contact")
        _length(distance, 2, f"{where}.distance")
        return cls(
            tick=d.req(o, "tick", d.as_int, where),
            robot=d.req(o, "robot", d.as_str, where),
            epoch=d.opt(o, "epoch", d.as_int, where) or 0,
            contact=(contact[0], contact[1]),
            distance=(distance[0], distance[1]),
            colours=d.req(o, "colours", d.as_list(ColourSense.from_json), where),
            signals=d.opt(o, "signals", d.as_list(d.as_float), where) or [],
            raw=o,
        )

    @property
    def signal(self) -> float:
        """The sum of this tick's signals (0 when there are none)."""
        return math.fsum(self.signals)


@dataclass(frozen=True)
class Lease:
    """One robot a brain holds: its epoch, and a setup when its brain must be built afresh."""

    robot: str
    epoch: int
    setup: Setup | None

    @classmethod
    def from_json(cls, value: Any, where: str = "lease") -> Lease:
        o = d.obj(value, where)
        return cls(
            robot=d.req(o, "robot", d.as_str, where),
            epoch=d.req(o, "epoch", d.as_int, where),
            setup=d.opt(o, "setup", Setup.from_json, where),
        )


@dataclass(frozen=True)
class LeaseQuery:
    """The server's lease query: the whole set of robots this brain holds from now on."""

    challenge: str
    reason: str
    leases: list[Lease]

    @classmethod
    def from_json(cls, value: Any, session: str, brain: str) -> LeaseQuery:
        where = "lease query"
        o = opened(value, where, session, brain)
        return cls(
            challenge=d.req(o, "challenge", d.as_str, where),
            reason=d.opt(o, "reason", d.as_str, where) or "",
            leases=d.req(o, "leases", d.as_list(Lease.from_json), where),
        )


@dataclass(frozen=True)
class BadFrame:
    """A frame of a tick query that could not be decoded: refused with ``message``."""

    robot: str | None
    epoch: int | None
    message: str


@dataclass(frozen=True)
class TickQuery:
    """The frames of one tick for (some of) the robots a brain holds."""

    tick: int
    frames: list[Frame | BadFrame]

    @classmethod
    def from_json(cls, value: Any, session: str, brain: str) -> TickQuery:
        where = "tick query"
        o = opened(value, where, session, brain)
        tick = d.req(o, "tick", d.as_int, where)
        raw_frames = d.req(o, "frames", d.as_list(d.as_any), where)
        frames: list[Frame | BadFrame] = []
        for i, f in enumerate(raw_frames):
            try:
                frame = Frame.from_json(f, f"frames[{i}]")
                if frame.tick != tick:
                    raise DecodeError(
                        f"frames[{i}].tick", f"{frame.tick} in a query of tick {tick}"
                    )
                frames.append(frame)
            except DecodeError as e:
                robot = f.get("robot") if isinstance(f, dict) else None
                epoch = f.get("epoch") if isinstance(f, dict) else None
                frames.append(
                    BadFrame(
                        robot if isinstance(robot, str) else None,
                        epoch if isinstance(epoch, int) and not isinstance(epoch, bool) else None,
                        str(e),
                    )
                )
        return cls(tick=tick, frames=frames)


@dataclass(frozen=True)
class Rejected:
    """One robot's reply the server refused: under which epoch, for which tick, and why."""

    robot: str
    epoch: int
    tick: int | None
    message: str


@dataclass(frozen=True)
class Rejection:
    """The server's word that it refused this brain's replies of ``tick`` (docs/PROTOCOL.md,
    "Rejections"), each with the server's reason."""

    tick: int
    rejected: list[Rejected]

    @classmethod
    def from_json(cls, value: Any, session: str, brain: str) -> Rejection:
        where = "rejection"
        o = opened(value, where, session, brain)
        tick = d.req(o, "tick", d.as_int, where)
        items = d.req(o, "rejected", d.as_list(d.as_json_object), where)
        rejected = []
        for i, r in enumerate(items):
            at = f"{where}.rejected[{i}]"
            rejected.append(
                Rejected(
                    robot=d.req(r, "robot", d.as_str, at),
                    epoch=d.req(r, "epoch", d.as_int, at),
                    tick=d.opt(r, "tick", d.as_int, at),
                    message=d.req(r, "message", d.as_str, at),
                )
            )
        return cls(tick=tick, rejected=rejected)


@dataclass(frozen=True)
class StateQuery:
    """A state query: ``what`` is ``digest`` or ``snapshot`` (with ``robot`` and maybe
    ``trace``); ``text`` is its parameters exactly as sent (what the signature covers)."""

    what: str
    robot: str | None
    trace: str | None
    text: str

    @classmethod
    def parse(cls, text: str) -> StateQuery:
        params = dict(kv.split("=", 1) for kv in re.split(r"[;&]", text) if "=" in kv)
        return cls(
            what=params.get("what", "digest"),
            robot=params.get("robot"),
            trace=params.get("trace"),
            text=text,
        )


# -- what a brain sends ------------------------------------------------------------------------
def claim(
    session: str, brain: str, robots: Sequence[str] | None, take_over: bool, key_share: str
) -> bytes:
    """A claim of ``robots`` (``None``: every remote robot of the session) with the brain's
    ``key_share`` (:attr:`KeyShare.public`, fresh for the claim)."""
    message: dict[str, Any] = {
        "protocol_version": PROTOCOL_VERSION,
        "session": session,
        "brain": brain,
        "robots": list(robots) if robots is not None else [],
        "take_over": take_over,
        "key_share": key_share,
    }
    if robots is None:
        message["all"] = True
    return encode(message)


@dataclass(frozen=True)
class ClaimReply:
    """The server's answer to a claim: setups, or a refusal (``refused_code``).

    ``key_share`` is the server's X25519 public key when it agreed a new lease key with this
    claim, ``None`` when it keeps the brain's current one."""

    setups: list[Setup]
    refused_code: str | None
    refused_message: str | None
    key_share: str | None = None

    @classmethod
    def from_json(cls, value: Any, session: str, brain: str) -> ClaimReply:
        where = "claim reply"
        o = opened(value, where, session, brain)
        refused = d.opt(o, "refused", d.as_json_object, where)
        share = d.opt(o, "key_share", d.as_str, where)
        if share is not None and not is_key_share(share):
            raise DecodeError(f"{where}.key_share", f"{share!r} is not 64 lowercase hex digits")
        return cls(
            setups=d.opt(o, "setups", d.as_list(Setup.from_json), where) or [],
            refused_code=str(refused.get("code", "refused")) if refused else None,
            refused_message=str(refused.get("message", "")) if refused else None,
            key_share=share,
        )


def envelope(session: str, brain: str, **fields: Any) -> bytes:
    """A message of a brain: the version, session and brain, then ``fields``, encoded."""
    return encode(
        {"protocol_version": PROTOCOL_VERSION, "session": session, "brain": brain, **fields}
    )


def lease_reply(session: str, brain: str, challenge: str, robots: Sequence[str]) -> bytes:
    return envelope(session, brain, answer=challenge, robots=list(robots))


def command(
    tick: int, robot: str, epoch: int, left: float, right: float, bias: Sequence[float] | None
) -> dict[str, Any]:
    """One command of a tick reply."""
    out: dict[str, Any] = {
        "protocol_version": PROTOCOL_VERSION,
        "tick": tick,
        "robot": robot,
        "epoch": epoch,
        "left": left,
        "right": right,
    }
    if bias is not None:
        out["bias"] = list(bias)
    return out


def refusal(robot: str, epoch: int, tick: int, message: str) -> dict[str, Any]:
    """One refusal of a tick reply. A frame too broken to name its robot and epoch cannot be
    refused: leave it out (the server counts the missing entry as a reject)."""
    return {"robot": robot, "epoch": epoch, "tick": tick, "message": message}


def tick_reply(
    session: str,
    brain: str,
    tick: int,
    commands: Sequence[Mapping[str, Any]],
    refused: Sequence[Mapping[str, Any]],
) -> bytes:
    return envelope(session, brain, tick=tick, commands=list(commands), refused=list(refused))


def digests_reply(
    session: str,
    brain: str,
    digests: Sequence[Mapping[str, Any]],
    refused: Sequence[Mapping[str, Any]],
) -> bytes:
    return envelope(session, brain, digests=list(digests), refused=list(refused))


def snapshot_reply(
    session: str,
    brain: str,
    robot: str,
    epoch: int,
    snapshot: Mapping[str, Any] | None,
    refused: str | None,
) -> bytes:
    if snapshot is not None:
        return envelope(session, brain, robot=robot, epoch=epoch, snapshot=dict(snapshot))
    return envelope(session, brain, robot=robot, epoch=epoch, refused=refused or "no snapshot")


def wheels(value: Any, robot: str) -> tuple[float, float]:
    """A brain's ``step`` result as two finite wheel speeds, or a TypeError/ValueError saying
    what is wrong with it."""
    try:
        left, right = value
        left, right = float(left), float(right)
    except (TypeError, ValueError) as e:
        raise TypeError(
            f"the brain of {robot} returned {value!r} from step(): expected (left, right) wheel "
            "speeds in m/s"
        ) from e
    if not (math.isfinite(left) and math.isfinite(right)):
        raise ValueError(f"the brain of {robot} returned wheel speeds {left}, {right}: not finite")
    return left, right


def biases(value: Any, colours: int, robot: str) -> list[float] | None:
    """A brain's ``biases()`` result as one finite float per colour of its setup (or None), or a
    TypeError/ValueError saying what is wrong with it."""
    if value is None:
        return None
    try:
        out = [float(b) for b in value]
    except (TypeError, ValueError) as e:
        raise TypeError(
            f"the brain of {robot} returned {value!r} from biases(): expected one bias per colour"
        ) from e
    if len(out) != colours:
        raise ValueError(
            f"the brain of {robot} returned {len(out)} biases from biases(), but its setup has "
            f"{colours} colours: one bias per colour, in the setup's order"
        )
    bad = [b for b in out if not math.isfinite(b)]
    if bad:
        raise ValueError(f"the brain of {robot} returned biases {out}: {bad} not finite")
    return out


def opened(value: Any, where: str, session: str, brain: str) -> dict[str, Any]:
    """A message's object, checked to be of this version, session and brain."""
    o = d.obj(value, where)
    check_version(o, where)
    _same(o, "session", session, where)
    _same(o, "brain", brain, where)
    return o


def _length(values: Sequence[Any], n: int, where: str) -> None:
    if len(values) != n:
        raise DecodeError(where, f"expected {n} values, got {len(values)}")


def _same(o: Mapping[str, Any], key: str, expected: str, where: str) -> None:
    got = o.get(key)
    if got != expected:
        raise DecodeError(f"{where}.{key}", f"{got!r}, this brain is {expected!r}")
