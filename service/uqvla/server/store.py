"""SQLite persistence: pools, cached scores, query batches, episodes, thresholds.

One ``Store`` over one connection; its tables are kept by domain in ``store_pools`` and
``store_episodes`` (the connection and schema in ``store_db``). Used by the services, never
by the math.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from google.protobuf.message import Message

from uqvla.server.store_db import SCHEMA
from uqvla.server.store_episodes import (
    DecisionRow,
    EpisodeClosed,
    EpisodeMissing,
    EpisodeRow,
    EpisodeTables,
    ThresholdRow,
    WrongEpisodeKey,
    key_matches,
)
from uqvla.server.store_pools import CandidateRow, PoolRow, PoolTables, QueryRow

__all__ = [
    "SCHEMA",
    "CandidateRow",
    "DecisionRow",
    "EpisodeClosed",
    "EpisodeMissing",
    "EpisodeRow",
    "PoolRow",
    "QueryRow",
    "Store",
    "ThresholdRow",
    "WrongEpisodeKey",
    "key_matches",
    "row_message",
]


class Store(PoolTables, EpisodeTables):
    """Every table over one connection (``Store(path)``; no path = in memory)."""


def row_message[M: Message](message_type: type[M], row: Any, **fields: Any) -> M:
    """``message_type`` with every field it shares with the store row ``row`` (a dataclass)
    copied by name, and ``fields`` for the rest: the one mapping of rows to wire messages, so a
    field added to both is carried without a second list of names."""
    names = {f.name for f in dataclasses.fields(row)}
    shared = {
        f.name: getattr(row, f.name) for f in message_type.DESCRIPTOR.fields if f.name in names
    }
    return message_type(**shared, **fields)
