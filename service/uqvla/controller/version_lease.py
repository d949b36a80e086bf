"""One service, several chains: a lease on the ensemble version it serves.

A stage that needs the service to serve one particular version (a selection, an evaluation
with its pool scores) holds a lease on that version for as long as it reads it. Holders of the
same version share the lease: round 0's evaluation of Pi_0 and every arm's first selection,
which reads Pi_0 too, run at once. A stage that needs another version waits until the last
holder has left, so the service never switches versions under a stage that reads it.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator


class VersionLease:
    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._version: str | None = None
        self._holders = 0

    @contextlib.contextmanager
    def hold(self, version: str) -> Iterator[None]:
        """Wait until nobody holds another version, then hold ``version`` until the block ends."""
        with self._changed:
            while self._holders and self._version != version:
                self._changed.wait()
            self._version = version
            self._holders += 1
        try:
            yield
        finally:
            with self._changed:
                self._holders -= 1
                if not self._holders:
                    self._version = None
                    self._changed.notify_all()

    @property
    def version(self) -> str | None:
        """The version held now (None: nobody holds one)."""
        return self._version
