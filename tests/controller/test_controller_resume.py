"""Kill the controller at several points of a round; the resumed run equals an uninterrupted one.

Each run is the real ``uqvla run`` command in a subprocess; ``UQVLA_CONTROLLER_KILL_AT`` makes
it die with os._exit right at the named point (uqvla.testing.faults, installed as the
controller's checkpoint hook). The chain covers a kill during selection (queries committed on the service, manifest not yet written), during
collection (one of the round's demos published), during training (weights written, marker not)
and during evaluation (rollouts done, marker not), then after a completed selection.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from uqvla.controller.atomic import read_json
from uqvla.controller.config import load_config
from uqvla.controller.datasets import ordered_table
from uqvla.controller.training import policy_config
from uqvla.testing.faults import ENV, EXIT_CODE, HOOK_ENV, kill_env
from uqvla_sim.dataset import episode_metadata

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
RUN = "save-vfd-seed0"
KILLS = [
    f"select-unsaved:{RUN}:1",
    f"collect-partial:{RUN}:1",
    f"train-unsaved:{RUN}:1",
    f"evaluate-unsaved:{RUN}:1",
    f"select:{RUN}:2",
]


def _config(tmp: Path) -> Path:
    data = yaml.safe_load((CONFIGS / "smoke.yaml").read_text())
    data |= {
        "name": "resume",
        "experiments": ["active"],
        "arms": [{"name": "save-vfd", "strategy": "save", "estimator": "vfd", "tau": 2.5}],
        "evaluation": {"rollouts_per_task": 1, "max_steps": 30, "execute_steps": 10},
    }
    path = tmp / "resume.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _uqvla_run(config: Path, out: Path, kill_at: str | None) -> int:
    env = dict(os.environ)
    env.pop(ENV, None)
    env.pop(HOOK_ENV, None)
    if kill_at:
        env |= kill_env(kill_at)
    cmd = [sys.executable, "-m", "uqvla.cli", "run", str(config), "--out", str(out)]
    return subprocess.run(cmd, env=env, timeout=900, capture_output=True, text=True).returncode


def _rounds(root: Path, rounds: int) -> list[dict]:
    return [read_json(root / f"runs/{RUN}/round_{r:03d}/manifest.json") for r in range(rounds + 1)]


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.timeout(1800)  # seven whole runs: > 600 s on a 2.0 GHz 2-core AMD box (CI at 63 min)
def test_killed_and_resumed_run_equals_uninterrupted(tmp_path: Path) -> None:
    config_path = _config(tmp_path)
    cfg = load_config(config_path)
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    assert _uqvla_run(config_path, ref, None) == 0
    # Pretraining is shared and was tested by the reference; start the killed run from a copy.
    killed.mkdir()
    for part in ("config.json", "pool", "pretrain"):
        src = ref / part
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, killed / part)
    for point in KILLS:
        assert _uqvla_run(config_path, killed, point) == EXIT_CODE, point
    assert _uqvla_run(config_path, killed, None) == 0

    a, b = _rounds(ref, cfg.rounds), _rounds(killed, cfg.rounds)
    for ma, mb in zip(a[1:], b[1:], strict=True):
        qa, qb = ma["selection"]["queries"], mb["selection"]["queries"]
        assert [q["candidate_id"] for q in qa] == [q["candidate_id"] for q in qb]
        np.testing.assert_allclose([q["score"] for q in qa], [q["score"] for q in qb], rtol=1e-5)
        assert ma["selection"]["task_weights"] == pytest.approx(
            mb["selection"]["task_weights"], rel=1e-5
        )
        assert ma["per_task_success"] == mb["per_task_success"]
        assert len(ma["collection"]["collected"]) == len(mb["collection"]["collected"])
        assert ma["training"]["final_loss"] == pytest.approx(mb["training"]["final_loss"], rel=1e-5)
        assert mb["stage"] == "done"

    # D_new: no demo lost or duplicated, and the same frames in the same (manifest) order
    pc = policy_config(cfg)
    tables = []
    for root, ms in ((ref, a), (killed, b)):
        keys = [q for m in ms[1:] for q in m["collection"]["collected"]]
        meta = episode_metadata(root / f"runs/{RUN}/d_new")
        assert sorted(row["query_id"] for row in meta) == sorted(keys)
        table, found = ordered_table(root / f"runs/{RUN}/d_new", keys, pc)
        assert found == keys
        tables.append(table)
    np.testing.assert_array_equal(tables[0].actions, tables[1].actions)
    np.testing.assert_array_equal(tables[0].state, tables[1].state)
    np.testing.assert_array_equal(tables[0].episode_end, tables[1].episode_end)
