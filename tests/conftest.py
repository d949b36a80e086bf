"""Shared test setup: CPU only, offscreen EGL rendering, deterministic torch."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

# Small tensor ops on 2 cores run far slower with two intra-op threads competing with the
# servers, workers and simulators the tests start; one thread keeps timings stable.
import torch  # noqa: E402

torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items):
    """Files that hold a slow test run first, each file's tests in their own order.

    scripts/test.sh gives two pytest-xdist workers whole files each, in collection order
    (``--no-loadscope-reorder``). Started late, the kill-and-resume file (~5 min) ran alone for
    the suite's last minutes while the other worker sat idle."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)  # a stable sort
