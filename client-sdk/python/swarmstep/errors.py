"""The exceptions of the swarmstep package: one per kind of failure, all under SwarmstepError."""

from __future__ import annotations

import json


class SwarmstepError(Exception):
    """Base class of every error this package raises."""


class ApiError(SwarmstepError):
    """The server answered a request with an error (docs/API.md, "Conventions").

    ``code`` is the server's stable code (``invalid_field``, ``not_found``, ``wrong_state``, ...),
    ``message`` says what to fix, ``field`` names the field at fault when one is, and ``status``
    is the HTTP status.
    """

    def __init__(
        self,
        status: int,
        code: str,
        message: str,
        field: str | None = None,
        method: str = "",
        path: str = "",
    ) -> None:
        self.status = status
        self.code = code
        self.message = message
        self.field = field
        self.method = method
        self.path = path
        where = f"{method} {path}: " if method else ""
        at = f" [field {field}]" if field else ""
        super().__init__(f"{where}{status} {code}{at}: {message}")

    @classmethod
    def from_body(cls, status: int, body: bytes, method: str = "", path: str = "") -> ApiError:
        """The error of an answer with this status and body (the server's error shape, or any
        other text)."""
        try:
            detail = json.loads(body)["error"]
            field = detail.get("field")
            return cls(
                status,
                str(detail["code"]),
                str(detail["message"]),
                str(field) if field is not None else None,
                method,
                path,
            )
        except (ValueError, KeyError, TypeError, AttributeError):
            text = body.decode("utf-8", "replace").strip()[:200] or f"HTTP {status}"
            return cls(status, "http_error", text, None, method, path)


class TransportError(SwarmstepError):
    """The server could not be reached, or the connection broke before an answer came."""


class DecodeError(SwarmstepError):
    """An answer (or a message over Zenoh) does not have the shape its schema gives it."""

    def __init__(self, where: str, what: str) -> None:
        self.where = where
        self.what = what
        super().__init__(f"{where}: {what}")


class AttachError(SwarmstepError):
    """A brain could not attach: wrong attach key, another protocol version, no such session."""


class ClaimRefused(AttachError):
    """The server refused a brain's claim, with one of the protocol's codes: ``held`` (another
    attached brain holds a robot: claim with ``take_over=True`` to replace it), ``not_remote``
    or ``bad_claim``."""

    def __init__(self, code: str, message: str) -> None:
        self.code = code
        self.message = message
        super().__init__(f"claim refused ({code}): {message}")


class UsageError(SwarmstepError, ValueError):
    """An argument the package refuses before anything is sent: a value JSON cannot carry (a NaN),
    a bare string where a list of robots is wanted, a malformed sweep grid. Also a ValueError."""


class MissingExtra(SwarmstepError, ImportError):
    """A module of the package needs an optional extra that is not installed; the message names
    the ``pip install`` that brings it. Also an ImportError."""

    def __init__(self, module: str, extra: str, missing: str, more: str = "") -> None:
        self.extra = extra
        super().__init__(
            f"{module} needs the package's [{extra}] extra, which is not installed (no module "
            f'{missing!r}): pip install "swarmstep[{extra}]" (from a checkout: pip install '
            f'"./client-sdk/python[{extra}]"){". " + more if more else ""}',
            name=missing,
        )


class SimulatorError(SwarmstepError, RuntimeError):
    """A simulator behind one of the paper's brains (Brian2, NEST) failed or has been closed.
    Also a RuntimeError."""


class ForkError(SwarmstepError):
    """This process was forked from one that had opened a Zenoh session, which cannot be used
    again in the child: start the child with the ``spawn`` method (docs/PYTHON.md, "Processes")."""


class ServerStartError(SwarmstepError):
    """A ``swarmstep serve`` process could not be started (binary missing, or it exited)."""


class SweepError(SwarmstepError):
    """A sweep (:func:`swarmstep.sweep`) failed: a part failed on every attempt (``failed`` maps
    each such part, ``"K/N"``, to its last error), or the merge refused the parts."""

    def __init__(self, message: str, failed: dict[str, str] | None = None) -> None:
        self.failed = dict(failed or {})
        super().__init__(message)
