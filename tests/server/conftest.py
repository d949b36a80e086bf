"""Fixtures for tests/server live in server_support.py (a unique module name, so test modules can
import its helpers whatever other test folders are collected in the same run)."""

from server_support import *  # noqa: F401,F403
