"""The HTTP client: one method per route of docs/API.md, typed answers, one exception type.

Paths come from the generated route table (``models.ROUTES``), answers are decoded by the
generated models, and every error answer raises :class:`~swarmstep.errors.ApiError` with the
server's ``code``, ``message`` and ``field``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import quote

import httpx

from . import _decode as d
from . import _process, models
from ._closing import Closing
from .errors import ApiError, DecodeError, TransportError, UsageError
from .models import (
    CreateSession,
    EventsPage,
    ExportFile,
    Health,
    HistoryView,
    NeuronList,
    NeuronSnapshot,
    PresetInfo,
    RemoteOptions,
    ResetRequest,
    RobotView,
    RunRequest,
    RunSummary,
    ServerView,
    SessionInfo,
    SignalRecord,
    SignalRequest,
    StepOutcome,
    StepRequest,
    SynapseList,
    WorldSnapshot,
)
from .stream import EventStream

_log = logging.getLogger("swarmstep")


def _retry_after(r: httpx.Response) -> float | None:
    """The pause a ``Retry-After`` header asks for, in seconds (its number form), if any."""
    try:
        pause = float(r.headers.get("retry-after", ""))
    except ValueError:
        return None
    return pause if math.isfinite(pause) and 0 <= pause <= 3600 else None


T = TypeVar("T")

#: What ``create_session`` returns: the session, with ``.id`` and ``.attach_key``.
Session = SessionInfo

DEFAULT_URL = "http://127.0.0.1:8080"

# A session has stopped (for `wait`) once its status is one of these.
STOPPED = ("paused", "finished", "failed")


def robot_list(robots: Iterable[str] | None, where: str) -> list[str] | None:
    """``robots`` as a list of robot ids; a bare string (a sequence of one-letter "ids" to
    Python) is refused, naming ``where``."""
    if robots is None:
        return None
    if isinstance(robots, (str, bytes)):
        raise UsageError(
            f"{where}: a list of robot ids is wanted, got the string {robots!r} "
            f"(write [{robots!r}] for that one robot)"
        )
    out = list(robots)
    bad = [r for r in out if not isinstance(r, str)]
    if bad:
        raise UsageError(f"{where}: robot ids are strings, got {bad[0]!r}")
    return out


@dataclasses.dataclass(frozen=True)
class Neuron(NeuronSnapshot):
    """One neuron as ``Client.neuron`` answers it: a :class:`NeuronSnapshot` whose ``trace`` (one
    sample per ``trace_dt_ms`` over the last step) and ``trace_dt_ms`` the route always fills."""

    trace: list[float] = dataclasses.field(default_factory=list)
    trace_dt_ms: float = 0.0

    @classmethod
    def of(cls, snapshot: NeuronSnapshot, where: str) -> Neuron:
        """``snapshot`` with its trace, or DecodeError if the answer had none."""
        if snapshot.trace is None or snapshot.trace_dt_ms is None:
            raise DecodeError(where, "the answer of one neuron has no trace (trace, trace_dt_ms)")
        fields = {f.name: getattr(snapshot, f.name) for f in dataclasses.fields(snapshot)}
        return cls(**fields)


class Client(Closing):
    """A client of one ``swarmstep serve``.

    ``base_url`` defaults to ``$SWARMSTEP_URL`` or ``http://127.0.0.1:8080``; ``token`` (default
    ``$SWARMSTEP_TOKEN``) is sent as ``Authorization: Bearer`` to a server started with
    ``--token``. ``timeout`` bounds every request but ``step`` (which takes as long as its ticks)
    and the live stream. A ``busy`` answer (503: the session is inside a long tick, or restoring
    its journal after a restart; the request was not applied) is sent again after the server's
    ``Retry-After`` for up to ``busy_wait`` seconds, then raised. Use it as a context manager, or
    call :meth:`close`.

    >>> c = Client()
    >>> s = c.create_session(preset="paper-sim1", seed=7)
    >>> c.run(s.id, until={"rewards": 5})
    >>> print(c.wait(s.id).tick, c.summary(s.id).state_hash)
    """

    def __init__(
        self,
        base_url: str | None = None,
        token: str | None = None,
        *,
        timeout: float = 60.0,
        busy_wait: float = 60.0,
    ) -> None:
        self.base_url = (base_url or os.environ.get("SWARMSTEP_URL") or DEFAULT_URL).rstrip("/")
        token = token if token is not None else os.environ.get("SWARMSTEP_TOKEN")
        self.token = token or None
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        self.timeout = timeout
        if not busy_wait >= 0:
            raise UsageError(f"busy_wait: {busy_wait!r} seconds; give 0 or more")
        self.busy_wait = busy_wait
        self._headers = headers
        self._pid = _process.pid()
        self._pool = self._open_pool()

    # -- plumbing ---------------------------------------------------------------------------
    def _open_pool(self) -> httpx.Client:
        return httpx.Client(
            base_url=self.base_url,
            headers=self._headers,
            timeout=httpx.Timeout(self.timeout, connect=10.0),
        )

    @property
    def _http(self) -> httpx.Client:
        """This process's connection pool: a forked child opens its own (the parent's sockets
        stay the parent's; a child that wrote on them would cross the two processes' answers)."""
        if self._pid != _process.pid():
            self._pid = _process.pid()
            self._pool = self._open_pool()
        return self._pool

    def close(self) -> None:
        """Close the connection pool."""
        if self._pid == _process.pid():
            self._pool.close()

    def __repr__(self) -> str:
        return f"Client({self.base_url!r})"

    def path(self, operation: str, **params: str) -> str:
        """The path of an operation of the OpenAPI document, its parameters filled in."""
        template = models.ROUTES[operation].path
        return template.format(**{k: quote(v, safe="") for k, v in params.items()})

    def request(
        self,
        operation: str,
        *,
        params: Mapping[str, str] | None = None,
        query: Mapping[str, Any] | None = None,
        body: Any = None,
        timeout: httpx.Timeout | None = None,
    ) -> httpx.Response:
        """Send one request of `operation` (an operationId); an error answer raises ApiError."""
        route = models.ROUTES[operation]
        path = self.path(operation, **(params or {}))
        kwargs: dict[str, Any] = {}
        if query:
            kwargs["params"] = {k: v for k, v in query.items() if v is not None}
        if body is not None:
            try:
                kwargs["content"] = json.dumps(body, allow_nan=False, separators=(",", ":"))
            except (ValueError, TypeError) as e:
                raise UsageError(f"{route.method} {path}: the request body is not JSON: {e}") from e
            kwargs["headers"] = {"Content-Type": "application/json"}
        if timeout is not None:
            kwargs["timeout"] = timeout
        give_up = time.monotonic() + self.busy_wait
        while True:
            try:
                r = self._http.request(route.method, path, **kwargs)
            except httpx.HTTPError as e:
                raise TransportError(f"{route.method} {self.base_url}{path}: {e}") from e
            if r.status_code < 400:
                return r
            err = ApiError.from_body(r.status_code, r.content, route.method, path)
            pause = _retry_after(r)
            if err.code != "busy" or pause is None or time.monotonic() + pause > give_up:
                raise err
            # Not applied: the same request again once the session can take it.
            _log.info("%s %s: %s; again in %.1f s", route.method, path, err.message, pause)
            time.sleep(pause)

    def _json(self, r: httpx.Response) -> Any:
        try:
            return r.json()
        except ValueError as e:
            raise DecodeError(str(r.url), f"the answer is not JSON: {e}") from e

    def _get(self, operation: str, decode: Callable[[Any, str], T], **kw: Any) -> T:
        return decode(self._json(self.request(operation, **kw)), operation)

    # -- health, presets --------------------------------------------------------------------
    def health(self) -> Health:
        """``GET /healthz``: the server's status, version and number of sessions."""
        return self._get("healthz", Health.from_json)

    def openapi(self) -> dict[str, Any]:
        """``GET /openapi.json``: the OpenAPI document of every route."""
        return self._get("openapi_json", d.as_json_object)

    def metrics(self) -> str:
        """``GET /metrics``: the server's metrics in the OpenMetrics text format."""
        return self.request("metrics").text

    def server(self) -> ServerView:
        """``GET /v1/server``: the server's version, durability, limits and Zenoh endpoints (the
        ``brain_endpoint`` a remote brain connects to)."""
        return self._get("server", ServerView.from_json)

    def presets(self) -> list[PresetInfo]:
        """``GET /v1/presets``: the shipped scenarios."""
        return self._get("list_presets", d.as_list(PresetInfo.from_json))

    def preset(self, name: str) -> dict[str, Any]:
        """``GET /v1/presets/{name}``: a preset's full config (edit it, give it as ``config``)."""
        return self._get("get_preset", d.as_json_object, params={"name": name})

    # -- sessions ---------------------------------------------------------------------------
    def sessions(self) -> list[SessionInfo]:
        """``GET /v1/sessions``: every session, oldest first."""
        return self._get("list_sessions", d.as_list(SessionInfo.from_json))

    def create_session(
        self,
        preset: str | None = None,
        *,
        config: Mapping[str, Any] | None = None,
        seed: int | None = None,
        brains: Mapping[str, str] | None = None,
        remote: RemoteOptions | Mapping[str, Any] | None = None,
    ) -> Session:
        """``POST /v1/sessions``: a new session, paused at tick 0.

        Give exactly one of ``preset`` (a name of :meth:`presets`) and ``config`` (a full config,
        e.g. an edited :meth:`preset`). ``seed`` defaults to the scenario's own. ``brains`` makes
        robots remote (``{"r1": "remote"}``: a brain attaches over Zenoh with the answer's
        ``attach_key``); ``remote`` is their deadline policy, e.g.
        ``{"deadline": "wait", "timeout_ms": 1000}``.
        """
        if isinstance(remote, Mapping):
            remote = RemoteOptions.from_json(dict(remote), "remote")
        body = CreateSession(
            preset=preset,
            config=None,
            seed=seed,
            brains=dict(brains) if brains is not None else None,
            remote=remote,
        ).to_json()
        if config is not None:
            # Sent as given: the server validates it and names the field at fault.
            body["config"] = dict(config)
        return self._get("create_session", SessionInfo.from_json, body=body)

    def session(self, id: str) -> SessionInfo:
        """``GET /v1/sessions/{id}``: status, tick, rewards, remote brains."""
        return self._get("get_session", SessionInfo.from_json, params={"id": id})

    def delete_session(self, id: str) -> None:
        """``DELETE /v1/sessions/{id}``."""
        self.request("delete_session", params={"id": id})

    def config(self, id: str) -> dict[str, Any]:
        """``GET /v1/sessions/{id}/config``: the scenario config the session runs."""
        return self._get("get_config", d.as_json_object, params={"id": id})

    def step(self, id: str, ticks: int = 1) -> StepOutcome:
        """``POST /v1/sessions/{id}/step``: advance ``ticks`` ticks; returns when they are done."""
        body = StepRequest(ticks=ticks).to_json()
        no_read_limit = httpx.Timeout(self.timeout, connect=10.0, read=None)
        return self._get(
            "step", StepOutcome.from_json, params={"id": id}, body=body, timeout=no_read_limit
        )

    def run(
        self,
        id: str,
        until: Mapping[str, int] | str,
        *,
        max_ticks: int | None = None,
        pace: float | None = None,
    ) -> SessionInfo:
        """``POST /v1/sessions/{id}/run``: run in the background until ``until`` holds:
        ``{"rewards": N}``, ``{"ticks": N}`` (total ticks) or ``"division_of_labour"``;
        ``max_ticks`` stops it anyway at that tick; ``pace`` paces it in wall-clock time (1.0:
        one robot step per ``timing.step_seconds``; ``None``: as fast as it goes). Follow it
        with :meth:`wait`."""
        until_json: Any = until if isinstance(until, str) else dict(until)
        body = RunRequest(until=until_json, max_ticks=max_ticks, pace=pace).to_json()
        return self._get("run", SessionInfo.from_json, params={"id": id}, body=body)

    def set_pace(self, id: str, pace: float | None) -> SessionInfo:
        """``PATCH /v1/sessions/{id}``: change the pace of the run in progress (``None``:
        unpaced from now on)."""
        return self._get(
            "patch_session", SessionInfo.from_json, params={"id": id}, body={"pace": pace}
        )

    def pause(self, id: str) -> SessionInfo:
        """``POST /v1/sessions/{id}/pause``: stop a running session after its tick in flight."""
        return self._get("pause", SessionInfo.from_json, params={"id": id})

    def reset(self, id: str, *, seed: int | None = None) -> SessionInfo:
        """``POST /v1/sessions/{id}/reset``: back to tick 0 with an empty signal log (under
        ``seed`` if given, else the session's seed)."""
        body = ResetRequest(seed=seed).to_json() if seed is not None else None
        return self._get("reset", SessionInfo.from_json, params={"id": id}, body=body)

    def wait(self, id: str, timeout: float | None = None, *, poll: float = 0.05) -> SessionInfo:
        """Wait until the session stops (``paused``, ``finished`` or ``failed``) and return it.

        A session ``waiting_for_brains`` has not stopped: it goes on when its brains answer.
        Raises ``TimeoutError`` after ``timeout`` seconds (default: no limit)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            s = self.session(id)
            if s.status in STOPPED:
                return s
            if deadline is not None and time.monotonic() >= deadline:
                raise TimeoutError(
                    f"session {id} still {s.status} at tick {s.tick} after {timeout} s: {s.reason}"
                )
            time.sleep(poll)

    # -- signals ----------------------------------------------------------------------------
    def signal(
        self,
        id: str,
        value: float,
        robots: list[str] | tuple[str, ...] | None = None,
        *,
        at_tick: int | None = None,
    ) -> SignalRecord:
        """``POST /v1/sessions/{id}/signals``: a reward (+1) or punishment (−1), in [−1, 1], to
        every robot or to ``robots`` (a list of robot ids: ``["r1"]``, not ``"r1"``), at the next
        tick or at ``at_tick``."""
        if (
            not isinstance(value, (int, float))
            or isinstance(value, bool)
            or not math.isfinite(value)
        ):
            raise UsageError(f"value: a number in [-1, 1] is wanted, got {value!r}")
        body = SignalRequest(value=value, robots=robot_list(robots, "robots"), at_tick=at_tick)
        return self._get(
            "post_signal", SignalRecord.from_json, params={"id": id}, body=body.to_json()
        )

    def signals(self, id: str) -> list[SignalRecord]:
        """``GET /v1/sessions/{id}/signals``: the signal log (``swarmstep run --signals`` replays
        it)."""
        return self._get("list_signals", d.as_list(SignalRecord.from_json), params={"id": id})

    # -- inspecting -------------------------------------------------------------------------
    def world(self, id: str) -> WorldSnapshot:
        """``GET /v1/sessions/{id}/world``: poses, wheel speeds, targets, chain position."""
        return self._get("world", WorldSnapshot.from_json, params={"id": id})

    def robots(self, id: str) -> list[RobotView]:
        """``GET /v1/sessions/{id}/robots``: every robot's pose, biases and active colours."""
        return self._get("robots", d.as_list(RobotView.from_json), params={"id": id})

    def robot(self, id: str, robot: str) -> RobotView:
        """``GET /v1/sessions/{id}/robots/{robot}``."""
        return self._get("robot", RobotView.from_json, params={"id": id, "robot": robot})

    def neurons(
        self, id: str, robot: str, *, module: str | None = None, role: str | None = None
    ) -> NeuronList:
        """``GET /v1/sessions/{id}/robots/{robot}/neurons``, filtered by ``module`` (a colour)
        and ``role`` (``contact``, ``distance``, ``target``, ``vision``, ``adaptation``,
        ``interneuron``, ``motor``)."""
        return self._get(
            "neurons",
            NeuronList.from_json,
            params={"id": id, "robot": robot},
            query={"module": module, "role": role},
        )

    def neuron(self, id: str, robot: str, name: str) -> Neuron:
        """``GET /v1/sessions/{id}/robots/{robot}/neurons/{name}``: one neuron, with its
        membrane-potential ``trace`` over the last step (always there, so typed ``list[float]``)."""
        snapshot = self._get(
            "neuron", NeuronSnapshot.from_json, params={"id": id, "robot": robot, "name": name}
        )
        return Neuron.of(snapshot, f"neuron {robot}/{name}")

    def synapses(self, id: str, robot: str) -> SynapseList:
        """``GET /v1/sessions/{id}/robots/{robot}/synapses``."""
        return self._get("synapses", SynapseList.from_json, params={"id": id, "robot": robot})

    def summary(self, id: str) -> RunSummary:
        """``GET /v1/sessions/{id}/summary``: what ``swarmstep run --json`` prints, with the same
        ``state_hash``."""
        return self._get("summary", RunSummary.from_json, params={"id": id})

    def history(self, id: str) -> HistoryView:
        """``GET /v1/sessions/{id}/history``: biases after every reward, targets reached,
        cycle lengths."""
        return self._get("history", HistoryView.from_json, params={"id": id})

    def events(self, id: str, *, since: int | None = None, limit: int | None = None) -> EventsPage:
        """``GET /v1/sessions/{id}/events``: the numbered events after ``since`` (at most
        ``limit``, up to 10000). Ask ``since=page.last_seq`` next time."""
        return self._get(
            "events",
            EventsPage.from_json,
            params={"id": id},
            query={"since": since, "limit": limit},
        )

    # -- exports ----------------------------------------------------------------------------
    def exports(self, id: str) -> list[ExportFile]:
        """``GET /v1/sessions/{id}/export``: the files ``swarmstep run --out DIR`` writes."""
        return self._get("export_list", d.as_list(ExportFile.from_json), params={"id": id})

    def export(self, id: str, name: str, path: str | os.PathLike[str] | None = None) -> str:
        """``GET /v1/sessions/{id}/export/{name}``: one export file's text (CSV, SVG or JSON),
        also written to ``path`` if given."""
        r = self.request("export_file", params={"id": id, "file": name})
        if path is not None:
            Path(path).write_bytes(r.content)
        return r.text

    # -- live stream ------------------------------------------------------------------------
    def stream(
        self,
        id: str,
        *,
        since: int | None = None,
        last_event_id: int | None = None,
        reconnect: bool = True,
        reconnect_timeout: float = 30.0,
    ) -> EventStream:
        """``GET /v1/sessions/{id}/stream``: the live stream as an iterator of
        :class:`~swarmstep.stream.StreamMessage` (``status``, ``tick``, ``event``, ``lagged``).

        ``since`` (or ``last_event_id``) starts with the numbered events after that sequence
        number. With ``reconnect`` (the default) a dropped connection, or a server that restarts,
        is resumed with ``Last-Event-ID`` so no event is missed or repeated; the iterator ends
        when the session is deleted, or raises TransportError when the server has not come back
        within ``reconnect_timeout`` seconds. Close it (or use it as a context manager) to stop
        early."""
        return EventStream(
            self._http,
            self.path("stream", id=id),
            since=since,
            last_event_id=last_event_id,
            reconnect=reconnect,
            reconnect_timeout=reconnect_timeout,
        )
