"""Workers forked from the fork server: already loaded, with the parent's environment.

The fork server is the interpreter's single one and may have been started by an earlier test,
with that test's environment: each test here changes the environment after starting it.
"""

from __future__ import annotations

import os
import sys

from uqvla_sim.executor import LocalProcessExecutor, fork_server
from uqvla_sim.jobs import CallJob

TARGET = "test_workers_fork_server"  # this module, as the worker imports it (pytest's sys.path)
# what the controller's fork server preloads (its list, uqvla.controller.workers.TRAINING_PRELOAD,
# is not imported here: a spawned worker imports this module and would load it all)
PRELOAD = ("pandas", "uqvla.training")


def worker_view(names: list[str], attempt: int) -> dict:
    return {
        "env": {name: os.environ.get(name) for name in names},
        "parent": os.getppid(),
        "loaded": [m for m in PRELOAD if m in sys.modules],
    }


def _view(start_method: str, names: list[str]) -> dict:
    job = CallJob("view", f"{TARGET}:worker_view", {"names": names})
    with LocalProcessExecutor(1, start_method=start_method) as ex:
        ex.submit_all([job])
        result = ex.gather()[job.job_id]
    assert result.ok, result.error
    return result.value


def test_a_forked_worker_has_the_parents_environment_and_the_preloaded_modules(
    monkeypatch,
) -> None:
    from uqvla.controller.workers import TRAINING_PRELOAD

    assert set(PRELOAD) <= set(TRAINING_PRELOAD)
    assert fork_server.start(TRAINING_PRELOAD)  # Linux has one
    # after the server started, so only the parent has it / only the server still has it
    monkeypatch.setenv("UQVLA_TEST_ADDED", f"added-{os.getpid()}")
    monkeypatch.delenv("HOME", raising=False)
    view = _view(fork_server.METHOD, ["UQVLA_TEST_ADDED", "HOME"])
    assert view["env"] == {"UQVLA_TEST_ADDED": f"added-{os.getpid()}", "HOME": None}
    assert view["parent"] != os.getpid()  # forked by the server, not started by this process
    assert view["loaded"] == list(PRELOAD)  # imported by the server, before the job came


def test_a_spawned_worker_is_this_process_child_and_imports_for_itself(monkeypatch) -> None:
    monkeypatch.setenv("UQVLA_TEST_ADDED", "spawned")
    view = _view("spawn", ["UQVLA_TEST_ADDED"])
    assert view["env"] == {"UQVLA_TEST_ADDED": "spawned"}
    assert view["parent"] == os.getpid()
    assert view["loaded"] == []  # it imported only what this job needs
