"""A fork server for worker processes that would otherwise each import the same heavy modules.

A spawned process starts a fresh interpreter: a member-training process spends ~6 s of CPU
importing torch, ``torch._dynamo`` (the optimizer's first ``zero_grad`` imports it) and pandas
before its first step, and each of the local executor's training processes pays that. With
multiprocessing's fork server, one server process imports them once and every worker forks
from it, already loaded. Started early (``start``), the server imports while the run does
other work, so the training processes start ready when their first job comes.

The server is the interpreter's one ``forkserver`` (multiprocessing keeps a single one per
process), started with this process's environment as it is then. A forked worker would inherit
that environment, not the parent's at the worker's start as a spawned one does, so
``LocalProcessExecutor`` hands each forked worker the parent's environment and ``apply_env``
installs it before the worker does anything (a fault-injection hook named in
``UQVLA_CONTROLLER_HOOK`` after the server started, say). Modules imported in the server read their import-time settings from the
server's environment, the controller's as the experiment started (Hugging Face's libraries
read ``HF_HUB_OFFLINE`` and their cache paths then); a setting changed later reaches only what
reads it at run time. So the preloads leave out MuJoCo, whose GL backend is fixed at import.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Mapping, Sequence

METHOD = "forkserver"


def available() -> bool:
    return METHOD in mp.get_all_start_methods()


def start(preload: Sequence[str]) -> bool:
    """Start the fork server now, importing ``preload`` in it, and return at once (the imports
    run in the server). Returns False where the platform has no fork server. A server already
    running keeps the modules it was started with: a worker then imports what it lacks."""
    if not available():
        return False
    from multiprocessing import forkserver

    mp.get_context(METHOD).set_forkserver_preload(list(preload))
    forkserver.ensure_running()
    return True


def apply_env(env: Mapping[str, str] | None) -> None:
    """Make this process's environment exactly ``env`` (None: keep it, a spawned worker)."""
    if env is None:
        return
    os.environ.clear()
    os.environ.update(env)
