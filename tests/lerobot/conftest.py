"""Fixtures for tests/lerobot live in lerobot_support.py (a unique module name, so test modules can
import its helpers whatever other test folders are collected in the same run)."""

from lerobot_support import *  # noqa: F401,F403
from lerobot_support import _one_torch_thread  # noqa: F401  (autouse; "import *" skips _names)
