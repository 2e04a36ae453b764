"""The paper's robot brain in other simulators — Brian2 (`swarmstep.brains.brian2`) and NEST
(`swarmstep.brains.nest`) — behind the remote-brain interface, plus the replay of a recorded
run (`swarmstep.brains.replay`). The simulator-independent half is `swarmstep.brains.common`.
Each simulator module imports its simulator, so import only the one you use."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .common import BrainConfigError, FrameRejected, SimulatorBrain

__all__ = ["BrainConfigError", "FrameRejected", "SimulatorBrain"]


def __getattr__(name: str) -> Any:
    # Imported on first use, so that `import swarmstep.brains.nest` without the extra reaches
    # that module's own check (which names the extra) before `common` needs numpy.
    if name in __all__:
        from . import common

        return getattr(common, name)
    raise AttributeError(name)
