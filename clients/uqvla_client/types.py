"""Plain-numpy observation type shared by robots, simulators, the service and the SDK.

Kept free of torch so a robot computer or a sim image can install the client alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Observation:
    """One decision-time observation, in LIBERO's format.

    images: camera name -> uint8 array (H, W, 3), e.g. {"agentview": ..., "wrist": ...}.
    state: float32 proprioception, e.g. 8-D (eef pos 3, axis-angle 3, gripper qpos 2).
    instruction: the task's language instruction.
    features: optional low-dimensional object features (poses of the task's objects).
    task_id / episode_id / step: bookkeeping used by the service for alarms and episodes.
    """

    state: np.ndarray
    instruction: str = ""
    images: dict[str, np.ndarray] = field(default_factory=dict)
    features: np.ndarray | None = None
    task_id: str = ""
    episode_id: str = ""
    step: int = 0

    def __post_init__(self) -> None:
        self.state = np.asarray(self.state, dtype=np.float32)
        if self.features is not None:
            self.features = np.asarray(self.features, dtype=np.float32)
