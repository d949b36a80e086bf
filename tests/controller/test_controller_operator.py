"""Operator mode: the controller stops after selection until a person records the queried demos.

The "operator" here is the sim workers' own recording tool (``uqvla-sim collect --from-queries``),
pointed at the service and D_new the controller names in ``operator_queries.json``; it records
LeRobotDataset episodes carrying the query ids and marks the queries recorded on the service.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import yaml

from uqvla.controller import load_config, run_experiment
from uqvla.controller.atomic import read_json
from uqvla.controller.datasets import published_keys

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.mark.slow
@pytest.mark.sim
def test_wait_for_operator_then_continue(tmp_path: Path) -> None:
    data = yaml.safe_load((CONFIGS / "smoke.yaml").read_text())
    data |= {
        "name": "operator",
        "experiments": ["active"],
        "arms": [{"name": "save-vfd", "strategy": "save", "estimator": "vfd", "tau": 2.5}],
        "rounds": 1,
        "evaluation": {"rollouts_per_task": 1, "max_steps": 20, "execute_steps": 10},
    }
    (tmp_path / "operator.yaml").write_text(yaml.safe_dump(data))
    cfg = load_config(tmp_path / "operator.yaml")
    root = tmp_path / "exp"
    errors: list[BaseException] = []

    def controller() -> None:
        try:
            run_experiment(
                cfg, root, wait_for_operator=True, operator_poll_s=0.5, operator_timeout_s=600
            )
        except BaseException as exc:  # surfaced below
            errors.append(exc)

    thread = threading.Thread(target=controller)
    thread.start()
    instructions = root / "runs/save-vfd-seed0/round_001/operator_queries.json"
    deadline = time.monotonic() + 600
    while not instructions.is_file():
        assert thread.is_alive() and time.monotonic() < deadline, errors
        time.sleep(1)
    ops = read_json(instructions)
    partial = read_json(root / "runs/save-vfd-seed0/round_001/manifest.partial.json")
    assert partial["stages_done"] == ["select"]  # stopped after selection
    time.sleep(2)
    assert thread.is_alive() and not (root / "runs/save-vfd-seed0/round_001/manifest.json").exists()

    from uqvla_sim.cli import main as sim_main

    code = sim_main(
        ["collect", "--dataset", ops["dataset"], "--service", ops["service"], "--from-queries",
         "--pool-id", ops["pool_id"], "--workers", "1", "--camera-size", "64"]
    )  # fmt: skip
    assert code == 0
    thread.join(600)
    assert not errors, errors
    m = read_json(root / "runs/save-vfd-seed0/round_001/manifest.json")
    wanted = {q["query_id"] for q in ops["queries"]}
    assert set(m["collection"]["collected"]) == wanted == published_keys(ops["dataset"])
    assert m["stage"] == "done" and m["training"]["query_ids"]
