"""swarmstep: the Python client of the swarmstep co-simulation server.

- :class:`Client` — every route of the HTTP API (docs/API.md), typed answers, :class:`ApiError`.
- :class:`Brain` and :func:`serve` — a remote brain over Zenoh (docs/PROTOCOL.md, version 4).
- :class:`LocalServer` — a ``swarmstep serve`` process of your own, on free loopback ports.
- ``swarmstep.gym`` — Gymnasium and PettingZoo environments (``pip install swarmstep[gym]``).
- :func:`sweep` — a ``swarmstep sweep`` as Ray tasks, merged (``pip install swarmstep[ray]``).
"""

from .brain import Brain, ServeResult, serve
from .client import Client, Neuron, Session
from .errors import (
    ApiError,
    AttachError,
    ClaimRefused,
    DecodeError,
    ForkError,
    MissingExtra,
    ServerStartError,
    SimulatorError,
    SwarmstepError,
    SweepError,
    TransportError,
    UsageError,
)
from .local import LocalServer
from .protocol import PROTOCOL_VERSION, ColourSense, Frame, Setup
from .stream import EventStream, StreamMessage
from .sweep import PartProgress, sweep

__version__ = "0.1.0"

__all__ = [
    "PROTOCOL_VERSION",
    "ApiError",
    "AttachError",
    "Brain",
    "ClaimRefused",
    "Client",
    "ColourSense",
    "DecodeError",
    "EventStream",
    "ForkError",
    "Frame",
    "LocalServer",
    "MissingExtra",
    "Neuron",
    "PartProgress",
    "ServeResult",
    "ServerStartError",
    "Session",
    "Setup",
    "SimulatorError",
    "StreamMessage",
    "SwarmstepError",
    "SweepError",
    "TransportError",
    "UsageError",
    "__version__",
    "serve",
    "sweep",
]
