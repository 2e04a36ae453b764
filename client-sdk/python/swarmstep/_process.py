"""What the package holds per process, and what it refuses after a ``fork``.

An HTTP client's connection pool belongs to the process that opened it: :class:`Client` opens
a new pool in a forked child (:func:`pid`, compared with the pid the pool was opened in), so a
parent and its children never share a socket. Zenoh cannot be used again in a child forked
from a process that has opened a Zenoh session: the Zenoh library's runtime threads stay behind
in the parent, and a session opened in the child waits for them forever. So the first Zenoh
session of a process is recorded (:func:`zenoh_opening`), and a forked child of that process
gets :class:`~swarmstep.errors.ForkError` instead of a session that hangs. A child forked before
any Zenoh session was opened (a parent that only made an environment to look at its spaces) is
free to open its own.
"""

from __future__ import annotations

import os

from .errors import ForkError

#: The pid of the process that opened this process's first Zenoh session (inherited by a fork).
_zenoh_pid: int | None = None


def pid() -> int:
    """The current process's id."""
    return os.getpid()


def zenoh_opening() -> None:
    """Called before every ``zenoh.open``: refuses in a child forked after the parent used Zenoh."""
    global _zenoh_pid
    me = os.getpid()
    if _zenoh_pid is not None and _zenoh_pid != me:
        raise ForkError(
            f"process {me} was forked from process {_zenoh_pid} after that one opened a Zenoh "
            "session (a swarmstep environment reset, a brain or a Link): Zenoh cannot run in "
            "such a child. Start the child with the 'spawn' method instead — "
            "multiprocessing.get_context('spawn'), or for Gymnasium's vector env "
            "gymnasium.make_vec(..., vectorization_mode='async', "
            "vector_kwargs={'context': 'spawn'}) — or make the parent's environments only "
            "after the children are started"
        )
    _zenoh_pid = me
