"""Appending to an existing dataset: refused before simulating when the features or the suite
differ (naming the feature), accepted when they match or mixing is asked for."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_workers_dataset import make_demo

import uqvla_sim.cli as sim_cli
from uqvla.training.synthetic import make_synthetic_dataset
from uqvla_sim.dataset import (
    DatasetLayoutError,
    DemonstrationWriter,
    MixedSuitesError,
    check_collect,
    episode_metadata,
    expected_features,
)

TASK = "tabletop/lift_red_cube"


class Simulated(Exception):
    """Raised by the patched executor: the collection got past validation."""


def _collect(root: Path, *extra: str) -> int:
    return sim_cli.main(["collect", "--dataset", str(root), "--episodes", "1", *extra])


def test_collect_cli_refuses_a_mismatched_dataset_before_simulating(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    import uqvla_sim.executor
    from uqvla_client.exit_codes import ExitCode

    root = tmp_path / "demos"
    DemonstrationWriter(root).append(make_demo(1, 2, size=8, task_id=TASK))

    def no_simulation(*args, **kwargs):
        raise Simulated

    monkeypatch.setattr(uqvla_sim.executor, "make_executor", no_simulation)
    assert _collect(root, "--tasks", TASK, "--camera-size", "16") == ExitCode.BAD_CONFIG
    message = capsys.readouterr().err
    assert "observation.images.agentview" in message and "(16, 16, 3)" in message
    assert len(message.strip().splitlines()) == 1  # one line, no traceback
    assert _collect(root, "--tasks", "robosuite/Lift", "--camera-size", "8") == ExitCode.BAD_CONFIG
    message = capsys.readouterr().err
    assert "task_id" in message and "--allow-mixed-suites" in message
    # Matching features, or another suite when asked for: validation passes, simulation starts.
    with pytest.raises(Simulated):
        _collect(root, "--tasks", TASK, "--camera-size", "8")
    with pytest.raises(Simulated):
        _collect(root, "--tasks", "robosuite/Lift", "--camera-size", "8", "--allow-mixed-suites")


def test_a_foreign_lerobot_dataset_is_refused_naming_the_feature(tmp_path: Path) -> None:
    root = make_synthetic_dataset(tmp_path / "synthetic", num_episodes=1, episode_len=3)
    with pytest.raises(DatasetLayoutError) as err:
        check_collect(root, [TASK], camera_size=32, render=True)
    assert err.value.field == "observation.environment_state"  # 6 object dims, ours are 14
    assert "(14,)" in str(err.value) and "(6,)" in str(err.value)
    with pytest.raises(DatasetLayoutError) as err:
        DemonstrationWriter(root).append(make_demo(1, 2, size=32))
    assert err.value.field == "observation.environment_state"


def test_mixing_suites_is_refused_unless_asked_for(tmp_path: Path) -> None:
    root = tmp_path / "demos"
    DemonstrationWriter(root).append(make_demo(1, 2, size=8, task_id=TASK))
    lift = make_demo(2, 2, size=8, task_id="robosuite/Lift", demo_id="rs")
    with pytest.raises(MixedSuitesError) as err:
        DemonstrationWriter(root).append(lift)
    assert err.value.field == "task_id" and "['tabletop']" in str(err.value)
    # Tasks of one suite mix freely (LIBERO's sub-suites are one suite, as in the configs).
    check_collect(root, [TASK, "tabletop/lift_can"], camera_size=8)
    with pytest.raises(MixedSuitesError):
        check_collect(tmp_path / "new", ["libero_10/0", TASK], camera_size=8)
    check_collect(tmp_path / "new", ["libero_10/0", "libero_spatial/1"], camera_size=8)
    assert DemonstrationWriter(root, allow_mixed_suites=True).append(lift) == 1
    assert [r["task_id"] for r in episode_metadata(root)] == [TASK, "robosuite/Lift"]


@pytest.mark.sim
def test_expected_features_are_what_a_real_env_records() -> None:
    """check_collect's spec (no env built) equals a real tabletop demonstration's features."""
    from uqvla_sim.dataset import Demonstration
    from uqvla_sim.envs import make_env

    env = make_env(TASK, camera_size=64)
    try:
        env.reset(0)
        for render in (True, False):
            demo = Demonstration(task="lift", task_id=TASK, init_state_id=0)
            demo.add(env.observe(render=render), np.zeros(7))
            assert demo.lerobot_features() == expected_features(TASK, camera_size=64, render=render)
    finally:
        env.close()


def test_another_fps_is_refused_naming_fps(tmp_path: Path) -> None:
    import json

    root = tmp_path / "demos"
    DemonstrationWriter(root).append(make_demo(1, 2, size=8, task_id=TASK))
    check_collect(root, [TASK], camera_size=8)  # the dataset as written fits
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps(info | {"fps": info["fps"] + 1}))
    with pytest.raises(DatasetLayoutError) as err:
        check_collect(root, [TASK], camera_size=8)
    assert err.value.field == "fps"


def test_checking_an_existing_dataset_does_not_import_lerobot(tmp_path: Path) -> None:
    """The controller checks D_new before every round's collection, in the process that hosts
    the service: importing lerobot.datasets there cost 4-7 s of one core holding the GIL."""
    import subprocess
    import sys

    root = tmp_path / "demos"
    DemonstrationWriter(root).append(make_demo(1, 2, size=8, task_id=TASK))
    code = (
        "import sys\n"
        "from uqvla_sim.dataset import check_collect\n"
        f"check_collect({str(root)!r}, [{TASK!r}], camera_size=8)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('lerobot', 'transformers')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
