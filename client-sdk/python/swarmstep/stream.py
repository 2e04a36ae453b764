"""The live stream (server-sent events) as an iterator that resumes with ``Last-Event-ID``.

Invariant: a numbered event is yielded once, in order — after a reconnection the server sends
only the events after the last id this iterator yielded (docs/API.md, "Live stream").
"""

from __future__ import annotations

import json
import time
from collections.abc import Generator, Iterator
from dataclasses import dataclass, field
from typing import Any

import httpx

from ._closing import Closing
from .errors import ApiError, DecodeError, TransportError
from .models import STREAM_DATA


@dataclass(frozen=True)
class StreamMessage:
    """One message of the live stream.

    ``event`` is its type: ``status`` (``data`` is a SessionInfo), ``tick`` (a TickFrame),
    ``event`` (a numbered event, e.g. a RewardEvent; ``id`` is its sequence number) or
    ``lagged`` (``data`` is how many messages this client was too slow to get). Types this
    version does not know keep their JSON as ``data``."""

    event: str
    data: Any
    id: int | None = None
    text: str = field(default="", repr=False)


class EventStream(Closing, Iterator[StreamMessage]):
    """Iterator over a session's live stream; see :meth:`swarmstep.Client.stream`."""

    def __init__(
        self,
        http: httpx.Client,
        path: str,
        *,
        since: int | None,
        last_event_id: int | None,
        reconnect: bool,
        reconnect_timeout: float,
    ) -> None:
        self._http = http
        self._path = path
        self._since = since
        #: Sequence number of the last numbered event yielded (what a reconnection resumes from).
        self.last_event_id = last_event_id
        self.reconnect = reconnect
        self.reconnect_timeout = reconnect_timeout
        #: How many times the stream was opened again after it ended or broke.
        self.reconnections = 0
        self._gen = self._messages()

    def __iter__(self) -> EventStream:
        return self

    def __next__(self) -> StreamMessage:
        return next(self._gen)

    def close(self) -> None:
        """Close the connection; the iterator ends."""
        self._gen.close()

    def _request(self) -> tuple[dict[str, str], dict[str, str]]:
        headers = {"Accept": "text/event-stream"}
        query: dict[str, str] = {}
        if self.last_event_id is not None:
            headers["Last-Event-ID"] = str(self.last_event_id)
        elif self._since is not None:
            query["since"] = str(self._since)
        return headers, query

    def _messages(self) -> Generator[StreamMessage, None, None]:
        first = True
        down_since: float | None = None
        while True:
            headers, query = self._request()
            try:
                with self._http.stream(
                    "GET",
                    self._path,
                    headers=headers,
                    params=query,
                    timeout=httpx.Timeout(10.0, read=None),
                ) as r:
                    if r.status_code >= 400:
                        r.read()
                        err = ApiError.from_body(r.status_code, r.content, "GET", self._path)
                        if not first and err.status == 404:
                            return  # the session was deleted while we were away
                        raise err
                    first = False
                    down_since = None
                    for message in parse(r.iter_lines()):
                        if message.id is not None:
                            self.last_event_id = message.id
                        yield message
            except httpx.HTTPError as e:
                if first or not self.reconnect:
                    raise TransportError(f"GET {self._path}: {e}") from e
                now = time.monotonic()
                down_since = down_since if down_since is not None else now
                if now - down_since > self.reconnect_timeout:
                    raise TransportError(
                        f"GET {self._path}: the server has not come back within "
                        f"{self.reconnect_timeout} s: {e}"
                    ) from e
                time.sleep(0.2)
            except ApiError:
                raise
            if not self.reconnect:
                return
            self.reconnections += 1
            if down_since is None:
                down_since = time.monotonic()


def parse(lines: Iterator[str]) -> Iterator[StreamMessage]:
    """Server-sent events from the lines of a stream (the WHATWG event-stream format)."""
    event = "message"
    data: list[str] = []
    ident: str | None = None
    for line in lines:
        if line == "":
            if data:
                yield decode(event, "\n".join(data), ident)
            event, data, ident = "message", [], None
            continue
        if line.startswith(":"):
            continue
        name, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if name == "event":
            event = value
        elif name == "data":
            data.append(value)
        elif name == "id":
            ident = value
    if data:
        yield decode(event, "\n".join(data), ident)


def decode(event: str, text: str, ident: str | None) -> StreamMessage:
    """Decode one message's data by its event type (models.STREAM_DATA)."""
    try:
        value = json.loads(text)
    except ValueError as e:
        raise DecodeError(f"stream {event}", f"data is not JSON: {e}") from e
    conv = STREAM_DATA.get(event)
    data = conv(value, f"stream {event}") if conv is not None else value
    seq = int(ident) if ident is not None and ident.isdigit() else None
    return StreamMessage(event=event, data=data, id=seq, text=text)
