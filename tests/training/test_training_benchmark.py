"""The low-dim acceptance benchmark runs end to end (tiny sizes here; see its docstring)."""

from __future__ import annotations

import json

from uqvla.training.benchmark import main


def test_benchmark_smoke(tmp_path, capsys) -> None:
    assert (
        main(
            [
                "--data",
                str(tmp_path),
                "--frames",
                "200",
                "--episode-len",
                "20",
                "--steps",
                "3",
                "--batch",
                "8",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    report = json.loads(out[out.index("{") :])
    assert report["frames"] == 200 and report["steps"] == 3
    for key in (
        "flow_loss",
        "flow_loss_mean_velocity",
        "action_mse",
        "action_mse_mean_chunk",
        "train_s",
    ):
        assert report[key] >= 0
