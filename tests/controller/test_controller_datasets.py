"""D_new bookkeeping on real LeRobotDataset folders: keys, timing-independent order, operator wait."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from uqvla.controller.datasets import ordered_table, published_keys
from uqvla.controller.rounds import wait_for_operator
from uqvla.policies.default import DefaultPolicyConfig
from uqvla_client.types import Observation
from uqvla_sim.dataset import Demonstration, DemonstrationWriter

CONFIG = DefaultPolicyConfig(chunk_len=4, cameras=(), feature_dim=14)


def _demo(query_id: str, length: int, marker: float) -> Demonstration:
    demo = Demonstration(
        task="lift the cube",
        task_id="t/a",
        init_state_id=int(marker),
        query_id=query_id,
        demo_id=query_id,
    )
    for t in range(length):
        obs = Observation(state=np.full(8, marker, np.float32), features=np.full(14, t, np.float32))
        demo.add(obs, np.full(7, marker + t / 100, np.float32))
    return demo


def test_episodes_come_back_in_key_order_whatever_the_publish_order(tmp_path: Path) -> None:
    root = tmp_path / "d_new"
    writer = DemonstrationWriter(root)
    for qid, n, mark in (("q-c", 3, 3.0), ("q-a", 5, 1.0), ("q-b", 2, 2.0), ("q-x", 4, 9.0)):
        writer.append(_demo(qid, n, mark))
    assert published_keys(root) == {"q-a", "q-b", "q-c", "q-x"}
    table, found = ordered_table(root, ["q-a", "q-b", "q-c", "q-missing"], CONFIG)
    assert found == ["q-a", "q-b", "q-c"]  # the operator's extra q-x is left out
    assert table is not None and len(table) == 5 + 2 + 3
    np.testing.assert_array_equal(table.state[:, 0], [1.0] * 5 + [2.0] * 2 + [3.0] * 3)
    np.testing.assert_array_equal(table.episode_end, [5] * 5 + [7] * 2 + [10] * 3)
    np.testing.assert_allclose(table.actions[5:7, 0], [2.0, 2.01])
    assert ordered_table(root, ["nope"], CONFIG) == (None, [])
    assert published_keys(tmp_path / "absent") == set()


def test_operator_mode_waits_until_every_query_is_recorded(tmp_path: Path) -> None:
    root = tmp_path / "d_new"
    queries = [
        {"query_id": q, "task_id": "t/a", "init_state_id": i, "instruction": "lift"}
        for i, q in enumerate(["q1", "q2"])
    ]

    def operator() -> None:  # records the two demos a little later, one at a time
        writer = DemonstrationWriter(root)
        for i, q in enumerate(["q1", "q2"]):
            time.sleep(0.3)
            writer.append(_demo(q, 2, float(i)))

    thread = threading.Thread(target=operator)
    start = time.monotonic()
    thread.start()
    wait_for_operator(queries, root, poll_s=0.05, timeout_s=60)
    thread.join()
    assert time.monotonic() - start >= 0.6
    assert published_keys(root) == {"q1", "q2"}


def test_operator_wait_times_out_naming_the_missing(tmp_path: Path) -> None:
    queries = [{"query_id": "q1", "task_id": "t/a", "init_state_id": 0, "instruction": "lift"}]
    with pytest.raises(TimeoutError, match="1 queries still unrecorded"):
        wait_for_operator(queries, tmp_path / "d_new", poll_s=0.05, timeout_s=0.2)
