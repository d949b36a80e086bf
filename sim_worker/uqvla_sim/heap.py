"""Cheap full garbage collections in long-lived worker processes: freeze what imports leave.

A sim worker imports robosuite, MuJoCo's bindings, numba, gRPC and, for its first dataset
write, LeRobot, HF ``datasets`` and torch: ~435,000 objects that live as long as the process.
Every full (generation-2) collection walks all of them, ~0.3 s on the 2-core study machine, and
a worker runs many: robosuite's ``MjSim.free`` calls ``gc.collect()`` for every env it closes
(each eviction from the env cache, and every cached env when the worker exits), and env builds
add enough long-lived objects to trigger automatic ones. In ``bench/study.py``'s new run each
worker ran 18-19, ~6 s of its CPU in a 164-s run; closing the cached envs at the end took
4.5 s of wall time with both cores busy.

``gc.freeze()`` moves every object alive now into a permanent generation that collections
skip, so a later full collection walks only what came after (0.08 s instead of 0.31 s with
six envs cached). The cost: an object alive at a freeze is never collected. Those are the
modules (alive for the process anyway) and what the jobs so far left cached, the envs in the
worker's cache among them: one of those evicted later keeps the objects of its reference
cycles (MuJoCo's model and data are freed with their last reference, ``MjSim.free`` deletes
them). That is bounded: a freeze happens only after a job that imported modules, a handful of
times per process.
"""

from __future__ import annotations

import gc
import sys

_modules_at_freeze = 0


def freeze_new_imports() -> bool:
    """Collect, then freeze everything alive, if modules were imported since the last freeze.

    Only worker processes call this (the executors' job loops): a library caller's process
    keeps its own collection behaviour. Returns True when it froze.
    """
    global _modules_at_freeze
    loaded = len(sys.modules)
    if loaded <= _modules_at_freeze:
        return False
    gc.collect()  # garbage goes now; only live objects are frozen
    gc.freeze()
    _modules_at_freeze = loaded
    return True
