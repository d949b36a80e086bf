"""In-process event bus feeding WatchScores (gRPC) and /v1/events (SSE).

Publishers and subscribers live on the server's event loop. Each subscriber has a bounded
queue; a slow dashboard loses its oldest events instead of stalling ``act``.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator

from uqvla_client.v1 import uncertainty_pb2 as pb


class EventBus:
    def __init__(self, max_buffer: int = 1024) -> None:
        self._subscribers: set[asyncio.Queue] = set()
        self._max_buffer = max_buffer
        self._closed = False

    @property
    def num_subscribers(self) -> int:
        return len(self._subscribers)

    def publish(self, event: pb.ScoreEvent) -> None:
        for q in list(self._subscribers):
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
            q.put_nowait(event)

    def close(self) -> None:
        """Wake every subscriber so streams end on shutdown."""
        self._closed = True
        for q in list(self._subscribers):
            with contextlib.suppress(asyncio.QueueFull):
                q.put_nowait(None)

    async def subscribe(
        self, episode_id: str = "", task_id: str = "", heartbeat_s: float | None = None
    ) -> AsyncIterator[pb.ScoreEvent | None]:
        """Yield matching events; yields None every ``heartbeat_s`` of silence (keep-alives)."""
        q: asyncio.Queue = asyncio.Queue(self._max_buffer)
        self._subscribers.add(q)
        try:
            while not self._closed:
                try:
                    event = await asyncio.wait_for(q.get(), heartbeat_s)
                except TimeoutError:
                    yield None
                    continue
                if event is None:
                    return
                if episode_id and event.episode_id != episode_id:
                    continue
                if task_id and event.task_id != task_id:
                    continue
                yield event
        finally:
            self._subscribers.discard(q)
