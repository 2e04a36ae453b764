"""The paper's robot brain in other simulators — Brian2 (`swarmstep.brains.brian2`) and NEST
(`swarmstep.brains.nest`) — behind the remote-brain interface, plus the replay of a recorded
run (`swarmstep.brains.replay`). The simulator-independent half is in modules that mirror the
Rust brain's: `params` (BrainParams), `network` (the layout), `noise` (ChaCha8),
`adaptation` (threshold adaptation) and `simulator` (`SimulatorBrain`, the robot step).
Each simulator module imports its simulator, so import only the one you use."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .params import BrainConfigError
    from .simulator import FrameRejected, SimulatorBrain

__all__ = ["BrainConfigError", "FrameRejected", "SimulatorBrain"]


def __getattr__(name: str) -> Any:
    # Imported on first use, so that `import swarmstep.brains.nest` without the extra reaches
    # that module's own check (which names the extra) before `simulator` needs numpy.
    if name == "BrainConfigError":
        from . import params

        return params.BrainConfigError
    if name in __all__:
        from . import simulator

        return getattr(simulator, name)
    raise AttributeError(name)
