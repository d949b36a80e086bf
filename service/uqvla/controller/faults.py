"""Fault injection for the resume tests: ``UQVLA_CONTROLLER_KILL_AT=<point>`` kills the process.

A point is "<stage>:<run>:<round>" (e.g. "collect:random-seed0:1"); the stages are the
markers of a round ("select", "collect", "train", "evaluate": right after the marker is
written), "<stage>-unsaved" (the stage's work is done but its marker not yet written) and
"collect-partial" (the first demonstration of the round is published, the others are not). The process dies with os._exit (no cleanup, no
atexit), like a SIGKILL, right after the named point's work was made durable.
"""

from __future__ import annotations

import os
import sys

ENV = "UQVLA_CONTROLLER_KILL_AT"
EXIT_CODE = 86


def armed(stage: str, run: str, round_index: int) -> bool:
    return os.environ.get(ENV) == f"{stage}:{run}:{round_index}"


def checkpoint(stage: str, run: str, round_index: int) -> None:
    if armed(stage, run, round_index):
        want = os.environ.get(ENV)
        print(f"[faults] killing the controller at {want}", file=sys.stderr, flush=True)
        os._exit(EXIT_CODE)
