"""swarmstep: the Python client of the swarmstep co-simulation server.

- :class:`Client` — every route of the HTTP API (docs/API.md), typed answers, :class:`ApiError`.
- :class:`Brain` and :func:`serve` — a remote brain over Zenoh (docs/PROTOCOL.md, version 3).
- :class:`LocalServer` — a ``swarmstep serve`` process of your own, on free loopback ports.
- ``swarmstep.gym`` — Gymnasium and PettingZoo environments (``pip install swarmstep[gym]``).
"""

from .client import Client, Session
from .errors import (
    ApiError,
    AttachError,
    ClaimRefused,
    DecodeError,
    ServerStartError,
    SwarmstepError,
    TransportError,
)
from .local import LocalServer
from .stream import EventStream, StreamMessage

__version__ = "0.1.0"

__all__ = [
    "ApiError",
    "AttachError",
    "ClaimRefused",
    "Client",
    "DecodeError",
    "EventStream",
    "LocalServer",
    "ServerStartError",
    "Session",
    "StreamMessage",
    "SwarmstepError",
    "TransportError",
    "__version__",
]
