"""The SSE line parser."""

from __future__ import annotations

from uqvla_client.sse import SseEvent, SseParser


def _feed(lines: list[str]) -> list[SseEvent]:
    parser = SseParser()
    return [e for e in (parser.feed(line) for line in lines) if e is not None]


def test_events_split_on_blank_lines_with_names_and_ids() -> None:
    events = _feed(["event: score", "id: 4", 'data: {"a": 1}', "", 'data: {"b": 2}', ""])
    assert events == [
        SseEvent("score", '{"a": 1}', "4"),
        SseEvent("message", '{"b": 2}', "4"),  # the last event id persists, per the spec
    ]


def test_multiline_data_comments_and_empty_events() -> None:
    events = _feed([": ping", "", "data: line1", "data:line2", "retry: 100", "", "event: x", ""])
    assert events == [SseEvent("message", "line1\nline2")]


def test_incomplete_event_is_not_emitted() -> None:
    assert _feed(["data: half"]) == []
