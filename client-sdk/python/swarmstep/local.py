"""A ``swarmstep serve`` process of our own: found, started on free loopback ports, stopped.

Used by the environments when they are given no server, and by the test suite. Invariant: the
process never outlives the LocalServer object (``stop``, the context manager, or at the latest
the interpreter's exit end it).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import threading
import time
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ._closing import Closing
from .errors import ServerStartError

ANNOUNCE = "listening on "


def find_binary(binary: str | os.PathLike[str] | None = None) -> Path:
    """The ``swarmstep`` binary: ``binary`` if given, else ``$SWARMSTEP_BIN``, else the one on
    PATH."""
    candidate = binary or os.environ.get("SWARMSTEP_BIN") or shutil.which("swarmstep")
    if not candidate:
        raise ServerStartError(
            "no swarmstep binary: put it on PATH, set SWARMSTEP_BIN, or pass binary= "
            "(cargo build --release puts it in target/release/swarmstep)"
        )
    path = Path(candidate)
    if not path.is_file() or not os.access(path, os.X_OK):
        raise ServerStartError(f"{path} is not an executable swarmstep binary")
    return path


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LocalServer(Closing):
    """``swarmstep serve --http 127.0.0.1:0 --zenoh tcp/127.0.0.1:PORT`` as a child process.

    ``url`` is the HTTP address it announced, ``zenoh`` the endpoint brains connect to. The
    server does not announce its Zenoh port, so a free port is chosen beforehand (and another
    one tried if it was taken in between). ``data_dir``, ``token`` and ``args`` go to
    ``swarmstep serve``; its log (stderr) is kept in ``log_path``.
    """

    def __init__(
        self,
        binary: str | os.PathLike[str] | None = None,
        *,
        data_dir: str | os.PathLike[str] | None = None,
        token: str | None = None,
        http: str = "127.0.0.1:0",
        zenoh: str | None = "auto",
        args: Sequence[str] = (),
        start_timeout: float = 30.0,
        log_level: str = "warn",
    ) -> None:
        self.binary = find_binary(binary)
        self.data_dir = Path(data_dir) if data_dir is not None else None
        self.token = token
        self.http = http
        self.zenoh_arg = zenoh
        self.args = list(args)
        self.start_timeout = start_timeout
        self.log_level = log_level
        self.url = ""
        self.zenoh = ""
        self._logdir = tempfile.TemporaryDirectory(prefix="swarmstep-serve-")
        self.log_path = Path(self._logdir.name) / "serve.log"
        self._proc: subprocess.Popen[str] | None = None
        self._finalizer: weakref.finalize[Any, Any] | None = None

    def start(self) -> LocalServer:
        """Start it and wait for its announced address; raises ServerStartError if it exits."""
        last = ""
        for _ in range(3):
            endpoint = None
            if self.zenoh_arg == "auto":
                endpoint = f"tcp/127.0.0.1:{free_port()}"
            elif self.zenoh_arg is not None:
                endpoint = self.zenoh_arg
            try:
                self._spawn(endpoint)
                self.zenoh = endpoint or ""
                return self
            except ServerStartError as e:
                last = str(e)
                if self.zenoh_arg != "auto" or "in use" not in last.lower():
                    raise
        raise ServerStartError(last)

    def _spawn(self, endpoint: str | None) -> None:
        cmd = [str(self.binary), "serve", "--http", self.http]
        cmd += ["--zenoh", endpoint if endpoint is not None else "off"]
        if self.data_dir is not None:
            cmd += ["--data-dir", str(self.data_dir)]
        cmd += self.args
        env = dict(os.environ)
        env.setdefault("RUST_LOG", self.log_level)
        if self.token:
            env["SWARMSTEP_TOKEN"] = self.token
        log = open(self.log_path, "a")  # noqa: SIM115 - the child owns it until it exits
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=log,
            stdin=subprocess.DEVNULL,
            text=True,
            env=env,
        )
        log.close()
        assert proc.stdout is not None
        first: list[str] = []
        reader = threading.Thread(
            target=lambda: first.append(proc.stdout.readline() if proc.stdout else ""), daemon=True
        )
        reader.start()
        reader.join(self.start_timeout)
        line = first[0].strip() if first else ""
        if not line.startswith(ANNOUNCE):
            _terminate(proc)
            tail = self.log_path.read_text(errors="replace")[-2000:].strip()
            raise ServerStartError(
                f"{' '.join(cmd)} did not announce its address"
                f" within {self.start_timeout} s (exit {proc.returncode}): {tail or line}"
            )
        self.url = line[len(ANNOUNCE) :]
        self._proc = proc
        # Keep reading stdout so that the child never blocks on a full pipe.
        threading.Thread(target=_drain, args=(proc,), daemon=True).start()
        self._finalizer = weakref.finalize(self, _terminate, proc)

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int | None:
        """SIGTERM (a graceful shutdown: sessions are written to the data dir), then SIGKILL after
        ``timeout`` seconds; returns the exit code."""
        if self._proc is None:
            return None
        code = _terminate(self._proc, timeout)
        if self._finalizer is not None:
            self._finalizer.detach()
        self._proc = None
        return code

    def kill(self) -> None:
        """SIGKILL at once (a crash)."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            self._proc = None

    def log(self) -> str:
        """What the server wrote to stderr so far."""
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def close(self) -> None:
        """Stop it (``stop()``)."""
        self.stop()

    def __enter__(self) -> LocalServer:
        return self.start() if self._proc is None else self

    def __repr__(self) -> str:
        return f"LocalServer(url={self.url!r}, zenoh={self.zenoh!r}, pid={self.pid})"


def _drain(proc: subprocess.Popen[str]) -> None:
    if proc.stdout is None:
        return
    for _ in proc.stdout:
        pass


def _terminate(proc: subprocess.Popen[str], timeout: float = 10.0) -> int | None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
    return proc.returncode


def wait_healthy(url: str, timeout: float = 10.0) -> None:
    """Wait until ``GET url/healthz`` answers (a server started elsewhere)."""
    import httpx

    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(url.rstrip("/") + "/healthz", timeout=2.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise ServerStartError(f"{url} does not answer /healthz")
        time.sleep(0.1)
