"""The interface every simulation backend implements (tabletop suite, plain robosuite, LIBERO).

Observations use LIBERO's format so a policy sees the same thing from every backend:
cameras "agentview" and "wrist" (uint8 H x W x 3, 128 x 128 by default), an 8-D state
(eef pos 3, axis-angle 3, gripper qpos 2), optional low-dim object features, 7-D actions
(OSC_POSE deltas + gripper) at 20 Hz.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from uqvla_client.types import Observation


@dataclass(frozen=True)
class TaskSpec:
    task_id: str  # e.g. "tabletop/lift_red_cube"
    instruction: str
    paraphrases: tuple[str, ...] = ()
    skill: str = ""  # "pick_lift", "pick_place", "stack", "push", "place_on_plate", ...
    max_steps: int = 300
    num_init_states: int = 50
    suite: str = ""
    split: str = "target"  # "target" | "pretrain"


@dataclass
class StepResult:
    success: bool
    info: dict = field(default_factory=dict)


class SimEnv(Protocol):
    task: TaskSpec

    def reset(self, init_state_id: int) -> None:
        """Restore the stored initial state `init_state_id` (reproducible)."""
        ...

    def observe(self, render: bool = True) -> Observation:
        """Current observation; cameras are rendered only when `render` is true."""
        ...

    def step(self, action: np.ndarray) -> StepResult: ...

    def success(self) -> bool: ...

    def expert_action(self) -> np.ndarray:
        """Scripted expert's next action from privileged simulator state."""
        ...

    def close(self) -> None: ...
