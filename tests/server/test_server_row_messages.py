"""Store rows become wire messages by field name (``store.row_message``), one mapping for all."""

from __future__ import annotations

import dataclasses

import pytest

from uqvla.server.episode_service import threshold_pb
from uqvla.server.selection_service import query_pb
from uqvla.server.store import DecisionRow, EpisodeRow, QueryRow, ThresholdRow, row_message
from uqvla_client.v1 import uncertainty_pb2 as pb

QUERY = QueryRow("q1", "b1", "p1", "demo/lift", "demo-lift-0003", "3", 0.25, "pending", "lift", "")
THRESHOLD = ThresholdRow("demo/lift", 0.5, 3, "vfd", 12, 0.95)
DECISION = DecisionRow(4, 0.125, {"vfd": 0.125, "gu": 0.5}, True, "2026-01-01T00:00:00Z")
EPISODE = EpisodeRow("e1", "demo/lift", "closed", True, "v2")


@pytest.mark.parametrize(
    ("message_type", "row", "not_in_row"),
    [
        (pb.Query, QUERY, set()),
        (pb.Threshold, THRESHOLD, set()),
        (pb.Decision, DECISION, set()),
        (pb.Episode, EPISODE, {"decisions"}),
    ],
)
def test_every_field_of_the_message_comes_from_its_row(message_type, row, not_in_row) -> None:
    row_fields = {f.name for f in dataclasses.fields(row)}
    wire = {f.name for f in message_type.DESCRIPTOR.fields}
    assert wire - not_in_row <= row_fields  # nothing the wire shows is left unset


def test_the_messages_are_the_bytes_the_hand_written_ones_were() -> None:
    assert query_pb(QUERY).SerializeToString() == pb.Query(
        query_id="q1",
        task_id="demo/lift",
        candidate_id="demo-lift-0003",
        init_state_id="3",
        score=0.25,
        status="pending",
        instruction="lift",
    ).SerializeToString(deterministic=True)
    assert threshold_pb(THRESHOLD) == pb.Threshold(
        task_id="demo/lift",
        threshold=0.5,
        window=3,
        estimator="vfd",
        num_episodes=12,
        quantile=0.95,
    )
    episode = row_message(pb.Episode, EPISODE, decisions=[row_message(pb.Decision, DECISION)])
    expected = pb.Episode(
        episode_id="e1",
        task_id="demo/lift",
        status="closed",
        success=True,
        ensemble_version="v2",
        decisions=[
            pb.Decision(
                step=4,
                vfd=0.125,
                scores={"vfd": 0.125, "gu": 0.5},
                alarm=True,
                created_at="2026-01-01T00:00:00Z",
            )
        ],
    )
    assert episode.SerializeToString(deterministic=True) == expected.SerializeToString(
        deterministic=True
    )
