"""Candidate pools for SAVE: the first observation of each stored initial state of a task."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from uqvla_sim.env_api import SimEnv


def pool_candidates(env: SimEnv, init_state_ids: Iterable[int]) -> list[dict[str, Any]]:
    """``register_pool`` candidates (candidate_id, task_id, observation, init_state_id).

    The candidate id encodes task and initial state, so a query names exactly the episode a
    collect job must reset to.
    """
    task_id = env.task.task_id
    out = []
    for i in init_state_ids:
        env.reset(int(i))
        obs = env.observe(render=True)
        obs.task_id = task_id
        out.append(
            {
                "candidate_id": f"{task_id}:{int(i)}",
                "task_id": task_id,
                "observation": obs,
                "init_state_id": str(int(i)),
            }
        )
    return out
