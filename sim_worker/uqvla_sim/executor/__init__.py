"""Executors with one interface: submit jobs, gather results keyed by job id."""

from __future__ import annotations

from uqvla_sim.executor.base import EventCallback, Executor
from uqvla_sim.executor.local import LocalProcessExecutor

EXECUTORS = ("local", "ray")


def make_executor(kind: str = "local", num_workers: int = 2, **kwargs) -> Executor:
    if kind == "local":
        return LocalProcessExecutor(num_workers, **kwargs)
    if kind == "ray":
        from uqvla_sim.executor.ray_executor import RayExecutor

        return RayExecutor(num_workers, **kwargs)
    raise ValueError(f"executor: {kind!r} not one of {EXECUTORS}")


__all__ = ["EXECUTORS", "EventCallback", "Executor", "LocalProcessExecutor", "make_executor"]
