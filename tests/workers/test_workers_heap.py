"""Worker processes freeze what their imports left for the garbage collector (uqvla_sim.heap).

The jobs below run in a real local worker process: they report ``gc.get_freeze_count()``, the
number of objects the collector no longer walks, as the worker sees it when the job runs.
"""

from __future__ import annotations

import gc
import importlib
import subprocess
import sys

from uqvla_sim.executor import LocalProcessExecutor
from uqvla_sim.jobs import CallJob

TARGET = "test_workers_heap"  # this module, as the worker imports it (pytest's sys.path)


def frozen_objects(attempt: int) -> int:
    return gc.get_freeze_count()


def import_then_count(module: str, attempt: int) -> int:
    importlib.import_module(module)
    return gc.get_freeze_count()


def _run(ex: LocalProcessExecutor, job: CallJob) -> int:
    ex.submit_all([job])
    result = ex.gather()[job.job_id]
    assert result.ok, result.error
    return result.value


def test_a_worker_freezes_after_a_job_that_imported_and_only_then() -> None:
    with LocalProcessExecutor(1) as ex:
        first = _run(ex, CallJob("first", f"{TARGET}:frozen_objects"))
        after_imports = _run(ex, CallJob("second", f"{TARGET}:frozen_objects"))
        # the first job imported this module (and the job machinery): frozen after it
        assert after_imports > first
        # nothing imported since: no new freeze (frozen objects can still be freed by their
        # reference counts, so the count may only fall)
        assert _run(ex, CallJob("third", f"{TARGET}:frozen_objects")) <= after_imports
        seen = _run(
            ex,
            CallJob("import", f"{TARGET}:import_then_count", {"module": "xml.dom.minidom"}),
        )
        assert seen <= after_imports  # the freeze comes after the job, not during it
        assert _run(ex, CallJob("last", f"{TARGET}:frozen_objects")) > seen


def test_freeze_new_imports_freezes_once_per_batch_of_imports() -> None:
    # in a fresh interpreter: freezing this test process would change its collector for good
    code = (
        "import gc\n"
        "from uqvla_sim.heap import freeze_new_imports as f\n"
        "a = f(); n = gc.get_freeze_count(); b = f()\n"
        "import xml.dom.minidom\n"
        "c = f()\n"
        "print(a, b, c, n > 0, gc.get_freeze_count() > n)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.split() == ["True", "False", "True", "True", "True"]
