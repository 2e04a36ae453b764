"""The paper's robot brain in other simulators — Brian2 (`swarmstep.brains.brian2`) and NEST
(`swarmstep.brains.nest`) — behind the remote-brain interface, plus the replay of a recorded
run (`swarmstep.brains.replay`). The simulator-independent half is `swarmstep.brains.common`.
Each simulator module imports its simulator, so import only the one you use."""

from .common import BrainConfigError, FrameRejected, SimulatorBrain

__all__ = ["BrainConfigError", "FrameRejected", "SimulatorBrain"]
