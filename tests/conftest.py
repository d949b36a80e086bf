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
