"""Fixtures for tests/clients live in clients_support.py (a unique module name, so test modules can
import its helpers whatever other test folders are collected in the same run)."""

from clients_support import *  # noqa: F401,F403
