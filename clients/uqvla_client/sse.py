"""A minimal Server-Sent Events parser (the subset of the WHATWG spec the service uses).

Fed one decoded line at a time (without the line terminator), it yields an :class:`SseEvent`
whenever a blank line ends an event. Comment lines (":" keep-alives) and events with no data
are skipped; multi-line ``data:`` fields are joined with "\\n" as the spec says.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SseEvent:
    event: str  # "message" unless the server named it
    data: str
    id: str = ""


class SseParser:
    def __init__(self) -> None:
        self._data: list[str] = []
        self._event = ""
        self._id = ""

    def feed(self, line: str) -> SseEvent | None:
        """Consume one line; return the event it completes, if any."""
        if line == "":
            return self._dispatch()
        if line.startswith(":"):
            return None  # comment / keep-alive ping
        name, sep, value = line.partition(":")
        if sep and value.startswith(" "):
            value = value[1:]
        if name == "data":
            self._data.append(value)
        elif name == "event":
            self._event = value
        elif name == "id":
            self._id = value
        # "retry" and unknown fields are ignored, as the spec says.
        return None

    def _dispatch(self) -> SseEvent | None:
        if not self._data:
            self._event = ""
            return None
        event = SseEvent(event=self._event or "message", data="\n".join(self._data), id=self._id)
        self._data = []
        self._event = ""
        return event
